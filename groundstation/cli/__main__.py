"""``python -m groundstation.cli``: the same as the ``groundstation`` console script."""

from groundstation.cli.main import main

main()
