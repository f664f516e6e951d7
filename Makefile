# Two commands do all the set-up: `make reproduce` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= results/paper

.PHONY: reproduce test test-slow bench train-deps clean

$(VENV)/.core: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $@

# Torch CPU build first (the local wheel), so stable-baselines3 does not pull a CUDA build.
$(VENV)/.train: $(VENV)/.core
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[test,train]"
	touch $@

reproduce: $(VENV)/.core
	$(PY) -m baselines.evaluate --scenario paper --out $(OUT)

test: $(VENV)/.train
	$(PY) -m pytest -q

test-slow: $(VENV)/.train
	$(PY) -m pytest -q -m slow

train-deps: $(VENV)/.train

$(VENV)/.bench: $(VENV)/.train
	$(PY) -m pip install -q -e ".[bench]"
	touch $@

bench: $(VENV)/.bench
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) results runs
