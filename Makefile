# Everything runs inside .venv/ at the repository root; `make train` and `make test` create it on demand.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
ARGS ?=

.PHONY: install train paper test test-slow lint bench bench-env sweep clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[dev,deploy]"
	$(PY) -m pip install --no-deps "norse==1.1.0"  # deploy's second runtime, without its unused torchvision
	touch $(STAMP)

# The main job: the spiking actor-critic on the fast preset (256 envs, minibatch PPO), ending with a
# deterministic evaluation on 1000 episodes, flights.gif and the report; it prints where they are.
train: $(STAMP)
	$(PY) -m uav_snn_rl.cli.train experiment=fast $(ARGS)

# The paper's protocol: one env, one PPO update per episode, 3000 episodes, seed 7; its report sets the
# block table beside the paper's Table 2 and the reference log
paper: $(STAMP)
	$(PY) -m uav_snn_rl.cli.train experiment=paper $(ARGS)

# The default suite on TEST_WORKERS processes (pytest-xdist): most tests wait on a CLI subprocess or run one
# thread, so two workers cut the wall time by a third on a 2-core machine (docs/design.md, "Tests")
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) $(ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(ARGS)

bench: $(STAMP)
	$(PY) tools/bench.py $(ARGS)

bench-env: $(STAMP)
	$(PY) tools/bench_env.py $(ARGS)

# A multi-seed Hydra sweep of conf/sweep/$(SWEEP).yaml (joblib, 2 jobs at a time); then uav-snn-aggregate DIR
SWEEP ?= default
sweep: $(STAMP)
	$(PY) -m uav_snn_rl.cli.train -m +sweep=$(SWEEP) $(ARGS)

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache
