# markovrl: the obvious targets. `make demo` and `make test` create .venv when missing.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast lint type bench docs gpu-wheels clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[all,dev]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/markovrl demo

# The whole suite, slow learning checks included (they are kept short).
test: $(STAMP)
	@$(BIN)/python -m pytest -n 2 -q; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests"; rc=0; fi; exit $$rc

test-fast: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

type: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[bench]'
	@for b in $$(ls benchmarks/[a-z]*.py | grep -v report.py); do \
	  echo "== $$b"; $(BIN)/python -m benchmarks.$$(basename $$b .py) || exit 1; done
	$(BIN)/python -m benchmarks.report

docs: $(STAMP)
	$(BIN)/python docs/make_figures.py

# The packages a GPU machine without network lacks (gymnasium, ale-py, tomli-w), as
# Python 3.12 wheels in .whl/, for benchmarks/gpu_session.sh (docs/gpu.md).
gpu-wheels: $(STAMP)
	$(BIN)/python -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 \
	  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
	  --platform manylinux2014_x86_64 -d .whl \
	  gymnasium==1.4.0 farama-notifications==0.0.4 ale-py==0.12.1 tomli-w==1.2.0

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
