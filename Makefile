# Set-up and the two jobs of README.md: `make demo` (the closed loop over real DDS, recorded,
# with its report) and `make test` (the whole suite, slow tests included, as CI runs it).
# Everything goes into a virtual environment built from pinned PyPI packages: no ROS install
# is needed. DDS discovery is kept on this host unless you say otherwise.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/demo
DURATION ?= 60

export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH ?= $(abspath $(VENV))

.PHONY: setup demo test test-fast bench compare lint clean

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.txt requirements-dev.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check -q -r requirements-dev.txt
	$(BIN)/pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	# setup.cfg puts the console scripts where ros2 run looks (lib/p3at_nmpc); link them
	# into the venv's bin as well, so that an activated venv has p3at, plant_node, ...
	for exe in $(VENV)/lib/p3at_nmpc/*; do ln -sf "../lib/p3at_nmpc/$$(basename $$exe)" $(BIN)/; done
	touch $@

demo: setup
	rm -rf $(OUT)
	$(BIN)/p3at launch --estimator mhe --controller nmpc --duration $(DURATION) --out $(OUT)

# The core's layers use both cores (pytest-xdist); the DDS tests run one at a time, since
# they time what their processes do. Both parts run, and a failure in either fails the target.
CORE_TESTS := test/unit test/closed_loop test/lint

test: setup
	$(BIN)/python -m pytest -q -n 2 $(CORE_TESTS); core=$$?; \
	$(BIN)/python -m pytest -q test/ros; ros=$$?; exit $$((core || ros))

test-fast: setup
	$(BIN)/python -m pytest -q -n 2 -m 'not slow' $(CORE_TESTS); core=$$?; \
	$(BIN)/python -m pytest -q -m 'not slow' test/ros; ros=$$?; exit $$((core || ros))

bench: setup
	$(BIN)/p3at bench

compare: setup
	$(BIN)/p3at compare --seeds 20 --out out/compare

clean:
	rm -rf $(VENV) out build install log *.egg-info
