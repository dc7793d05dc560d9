# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck pytest bench look clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/groundstation demo

test: $(STAMP) lint typecheck pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check protocol sim_robot groundstation analysis tests bench

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: $(STAMP)
	$(VENV)/bin/pytest -q

bench: $(STAMP)
	$(PY) bench/protocol.py
	$(PY) bench/sim.py
	$(PY) bench/ingest.py
	$(PY) bench/analysis.py
	$(PY) bench/rerun.py

# Opt-in, outside `make test`: the Rerun viewer on a recorded session, rendered headless
# with Debian's Vulkan software driver (lavapipe), screenshot to docs/rerun.png.
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
look: $(STAMP)
	@dpkg -s mesa-vulkan-drivers >/dev/null 2>&1 || { \
	  echo "installing mesa-vulkan-drivers (the Vulkan software renderer) from Debian"; \
	  $(SUDO) apt-get update -qq && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers; }
	$(PY) docs/look.py

clean:
	rm -rf $(VENV)
