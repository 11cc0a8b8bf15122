# Two commands: `make demo` (bootstrap + main job) and `make test` (bootstrap + tests).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.bootstrap-stamp
# DDS stays on loopback in every run started from here (network rule of the project).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export OPENBLAS_NUM_THREADS := 1
DEMO_DOMAIN ?= 42
TEST_DOMAIN ?= 43

.PHONY: venv demo test lint bench clean

venv: $(STAMP)

$(STAMP): requirements.txt constraints.txt setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@# setup.cfg puts console scripts in lib/lrmpc_ros (where `ros2 run` looks); expose them in bin too
	for f in $(VENV)/lib/lrmpc_ros/*; do ln -sf "$$(readlink -f $$f)" $(VENV)/bin/; done
	touch $(STAMP)

demo: venv
	ROS_DOMAIN_ID=$(DEMO_DOMAIN) $(VENV)/bin/lrmpc-launch --scenario single-dg-harmonic --controller lrmpc

test: venv
	@# two workers, one test file each at a time (module fixtures built once); their ROS
	@# domains are disjoint (test/conftest.py)
	ROS_DOMAIN_ID=$(TEST_DOMAIN) $(PY) -m pytest -q -n 2 --dist loadfile test

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports

bench: venv
	$(PY) benchmarks/bench_controller.py
	$(PY) benchmarks/bench_gp.py

clean:
	rm -rf $(VENV) build *.egg-info
