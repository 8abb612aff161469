# One-command entry points. Each target creates .venv (if needed), installs sctqp with its extras, and runs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test test-fast bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(VENV)/bin/sctqp demo --out out/demo

test: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest -q

test-fast: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	MUJOCO_GL=egl $(PY) benchmarks/run.py

lint: $(STAMP)
	$(VENV)/bin/ruff check sctqp tests experiments benchmarks
	$(VENV)/bin/ruff format --check sctqp tests experiments benchmarks

clean:
	rm -rf $(VENV) out
