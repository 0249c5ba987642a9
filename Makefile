# Two entry points: `make demo` and `make test`.  Both create or refresh .venv from
# requirements.lock first (only python3 and make are needed on a fresh clone), then
# run the demo trial once without output: numba compiles its kernels on first call into
# an on-disk cache, and without this the first `make demo` on a fresh clone would time
# ≈ 5 s of compilation inside its loop (real-time factor 1.1 instead of ≈ 2.4).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_OUT ?= runs/demo

.PHONY: venv demo test lint bench bench-tsid mutation clean

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@echo "compiling the numba kernels once (the demo trial, no output; ~30 s) ..."
	$(VENV)/bin/ipcontrol run bongo --controller rhc --out $(VENV)/warmup --overwrite --quiet --no-plots > /dev/null
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/ipcontrol run bongo --controller rhc --out $(DEMO_OUT) --overwrite

test: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks
	$(VENV)/bin/mypy
	$(PY) -m pytest -n 2 -q

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks
	$(VENV)/bin/mypy

# The world and trial benchmarks, then the in-trial speed figures in one JSON, benchmarks/results/speed.json: the
# rhc/base/mixing control ticks inside trials, the plant-alone ceiling, and TSID's step
# when .venv-tsid exists (`make bench-tsid` builds it), skipped with a line otherwise.
bench: $(STAMP)
	$(PY) benchmarks/bench_world.py
	$(PY) benchmarks/bench_trial.py
	$(PY) benchmarks/bench_speed.py

# TSID vs our mixing step (issue 6): builds .venv-tsid on first use (a C++ build,
# ~10 min), then alternates the two benchmarks.  Not part of `make test` or CI.
bench-tsid: $(STAMP)
	bash benchmarks/tsid/setup_env.sh
	$(PY) benchmarks/tsid/compare.py

# Mutation testing of the core modules (issue 21; mutmut 3.8.1, hours on 2 cores): each
# module in a scratch copy, results in benchmarks/results/mutation/.  Not part of
# `make test`.  MODULES=rhc_observer (a subset) or empty (all seven).
MODULES ?=
mutation: $(STAMP)
	$(PY) benchmarks/mutation/run_mutmut.py $(MODULES)

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
