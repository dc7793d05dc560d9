"""The benchmarks, each run as ``python bench/NAME.py``, and the harness they share with the
end-to-end tests (:mod:`bench.harness`)."""
