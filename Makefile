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

test: setup
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m 'not slow'

bench: setup
	$(BIN)/p3at bench

compare: setup
	$(BIN)/p3at compare --seeds 20 --out out/compare

clean:
	rm -rf $(VENV) out build install log *.egg-info
