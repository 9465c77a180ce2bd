# Everything runs inside .venv/ at the repository root; `make train` and `make test` create it on demand.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ARGS ?=

.PHONY: install train test test-slow bench bench-env sweep clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[dev]"
	touch $(STAMP)

train: $(STAMP)
	$(PY) -m uav_snn_rl.train $(ARGS)

test: $(STAMP)
	$(PY) -m pytest $(ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(ARGS)

bench: $(STAMP)
	$(PY) tools/bench.py $(ARGS)

bench-env: $(STAMP)
	$(PY) tools/bench_env.py $(ARGS)

# A multi-seed Hydra sweep of conf/sweep/$(SWEEP).yaml (joblib, 2 jobs at a time); then uav-snn-aggregate DIR
SWEEP ?= default
sweep: $(STAMP)
	$(PY) -m uav_snn_rl.train -m +sweep=$(SWEEP) $(ARGS)

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
