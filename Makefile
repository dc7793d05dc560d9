# Two commands on a fresh machine: `make demo` and `make test`. Both create .venv.
# `make interop` (opt-in, heavy) checks the robot and its logs with MAVProxy, MAVSDK,
# pymavlink's mavlogdump, the TypeScript MCAP reader and rerun, in tool environments
# of its own (.venv-interop, interop/node/node_modules).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
IVENV := .venv-interop
ISTAMP := $(IVENV)/.installed
NODE_STAMP := interop/node/node_modules/.installed

.PHONY: bytecode demo test lint typecheck pytest bench look interop screenshots figures c-headers clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	$(MAKE) bytecode
	touch $(STAMP)

# PYTHONDONTWRITEBYTECODE (set here and in CI) keeps Python from caching what it
# compiles, so every command would compile the generated dialect again (1.8 MB of
# source, 70 MB and a second of its start-up). compileall writes the cache all the same;
# an import then reads it, and recompiles in memory only what changed since.
bytecode:
	$(PY) -m compileall -q protocol sim_robot analysis groundstation bench

demo: $(STAMP)
	$(VENV)/bin/groundstation demo

test: $(STAMP) lint typecheck pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check protocol sim_robot groundstation analysis tests bench interop docs

typecheck: $(STAMP)
	$(VENV)/bin/mypy
	# interop's scripts import tools that only .venv-interop has (MAVSDK): Any here.
	$(VENV)/bin/mypy --ignore-missing-imports interop

pytest: $(STAMP)
	# Four workers on two cores (most end-to-end tests wait on a real-time robot), a test
	# file each at a time (module fixtures are built once), the longest files first
	# (tests/conftest.py LONGEST_FIRST) so that the workers end together.
	# The slowest tests are named at the end, to keep the suite short.
	$(VENV)/bin/pytest -q -n 4 --dist loadfile --no-loadscope-reorder --durations=15

bench: $(STAMP) bytecode
	$(PY) bench/protocol.py
	$(PY) bench/sim.py
	$(PY) bench/ingest.py
	$(PY) bench/analysis.py
	$(PY) bench/rerun.py
	$(PY) bench/dashboard.py
	$(PY) bench/fence.py
	$(PY) bench/loss.py
	$(PY) bench/links.py
	$(PY) bench/fuzz.py
	$(PY) bench/faults.py

# Opt-in, outside `make test`: the Rerun viewer on a recorded session, rendered headless
# with Debian's Vulkan software driver (lavapipe), screenshot to docs/rerun.png.
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
look: $(STAMP)
	@dpkg -s mesa-vulkan-drivers >/dev/null 2>&1 || { \
	  echo "installing mesa-vulkan-drivers (the Vulkan software renderer) from Debian"; \
	  $(SUDO) apt-get update -qq && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers; }
	$(PY) docs/look.py

# MAVProxy and mavlogdump read the robot's own messages with its dialect: the checked-in
# module is copied beside pymavlink's (same mavgen version, pinned in requirements.txt).
$(ISTAMP): interop/requirements.txt protocol/generated/balancebot.py
	test -x $(IVENV)/bin/python || $(PYTHON) -m venv $(IVENV)
	$(IVENV)/bin/python -m pip install --quiet --upgrade pip
	$(IVENV)/bin/python -m pip install --quiet -r interop/requirements.txt
	cp protocol/generated/balancebot.py "$$($(IVENV)/bin/python -c 'import os, pymavlink.dialects.v20 as d; print(os.path.dirname(d.__file__))')/balancebot.py"
	touch $@

$(NODE_STAMP): interop/node/package.json interop/node/package-lock.json
	command -v node >/dev/null && command -v npm >/dev/null || { \
	  echo "installing nodejs and npm from Debian"; \
	  $(SUDO) apt-get update -qq && \
	  $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends nodejs npm; }
	cd interop/node && npm ci --no-audit --no-fund --loglevel=error
	touch $@

interop: $(STAMP) $(ISTAMP) $(NODE_STAMP)
	$(PY) -m interop

# Opt-in, outside `make test`: the README's picture of the dashboard, from a real run
# against `sim serve` (docs/drive.svg, and docs/drive.png drawn from the same frame).
screenshots: $(STAMP)
	$(PY) docs/screenshots.py

# The dialect's C headers for a robot's own firmware (docs/firmware.md), generated with
# the pinned mavgen (pymavlink, pyproject.toml) into build/mavlink/. With a C compiler
# here, a small program packs the robot's messages with them and parses them back.
C_HEADERS := build/mavlink
c-headers: $(STAMP)
	$(PY) -m protocol.generate --c $(C_HEADERS)
	@if command -v cc >/dev/null 2>&1; then \
	  cc -std=c99 -Wall -Wextra -Werror -Wno-address-of-packed-member -I$(C_HEADERS) \
	    protocol/c/check_headers.c -o $(C_HEADERS)/check_headers && \
	  $(C_HEADERS)/check_headers >/dev/null && \
	  echo "the headers compile; frames packed with them parse back"; \
	else \
	  echo "no C compiler here: the headers are generated, not compiled"; \
	fi

# The README's tour, run as a user runs it: its figures and outputs into docs/tour/.
figures: $(STAMP)
	$(PY) docs/tour.py

clean:
	rm -rf $(VENV) $(IVENV) interop/node/node_modules build
