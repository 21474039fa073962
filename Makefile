# recepfl — every target creates the virtual environment when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
PYTEST := $(BIN)/python -m pytest

.PHONY: venv test test-slow test-all bench report clean distclean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --no-compile --upgrade pip
	$(BIN)/python -m pip install -q --no-compile -e '.[test]'
	@touch $(STAMP)

venv: $(STAMP)

## make test: the fast test suite (under 5 minutes on 2 cores)
test: $(STAMP)
	$(PYTEST) -q -m "not slow"

## make test-slow: the tests marked slow
test-slow: $(STAMP)
	$(PYTEST) -q -m slow; rc=$$?; if [ $$rc -eq 5 ]; then echo "no slow tests"; exit 0; fi; exit $$rc

test-all: $(STAMP)
	$(PYTEST) -q

## make bench: benchmarks, ratios against in-process baselines -> benchmarks/RESULTS.md
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

## make report: the whole pipeline on sample_data/ with the settings in pipelines/
include pipelines/report.mk

clean:
	rm -rf build report

distclean: clean
	rm -rf $(VENV)
