# recepfl — every target creates the virtual environment when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
PYTEST := $(BIN)/python -m pytest

.PHONY: venv test test-slow test-all test-pythons bench report clean distclean

# The wheels of every dependency (and of the build backend), kept outside the clone: a fresh clone
# installs from them offline — no index page read, nothing downloaded (~30 % less CPU, and none of the
# network's wall time). When they do not satisfy pyproject.toml (the first time, a new dependency)
# they are fetched from the configured indexes (pip download) and the install is retried; if that
# fails too, plain pip installs as before. WHEELHOUSE= (empty) turns it off; remove the folder to
# take newer releases.
WHEELHOUSE ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/recepfl/wheels
PIP_INSTALL := $(BIN)/python -m pip install -q --no-compile
# the project built by the venv's own setuptools (≥ 77) and wheel when it has them, without pip's
# isolated build environment (≈ 3 s: a second venv with setuptools installed into it)
NO_ISOLATION = $$($(BIN)/python -c "import setuptools, wheel, sys; sys.exit(int(setuptools.__version__.split('.')[0]) < 77)" 2>/dev/null && echo --no-build-isolation)
OFFLINE      = $(PIP_INSTALL) --no-index --find-links '$(WHEELHOUSE)' $(NO_ISOLATION) -e '.[test]'
# pip, setuptools and wheel for a venv made without pip: installed from the wheelhouse and the
# interpreter's own bundled pip wheel by the interpreter's pip (≥ 22.3: --python) in ≈ 1 s, where
# ensurepip takes ≈ 3 s (it byte-compiles pip); ensurepip when that cannot be done
BUNDLED   = $$($(PYTHON) -c "import ensurepip, os; print(os.path.join(os.path.dirname(ensurepip.__file__), '_bundled'))" 2>/dev/null)
BOOTSTRAP = $(PYTHON) -m pip --python $(BIN)/python install -q --no-compile --no-index --find-links '$(WHEELHOUSE)' \
            --find-links "$(BUNDLED)" pip 'setuptools>=77' wheel

# uv (astral-sh/uv, a Rust installer) where it can be had: it unpacks each wheel once into its own
# cache (~/.cache/uv) and hard-links the files into every venv — 1.4 s for the 560 MB of this venv,
# where pip unpacks them again in every clone (8.7 s, the only stage of a fresh `make report` that
# keeps one core idle). It lives beside the wheelhouse ($(UV_HOME)), installed once from there
# (its wheel is fetched with the others). UV= (empty), or any failure of it, keeps the pip path.
UV_HOME ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/recepfl/uv
UV      ?= $(UV_HOME)/bin/uv
UV_GET   = $(PYTHON) -m pip install -q --no-compile --target '$(UV_HOME)' --no-index --find-links '$(WHEELHOUSE)' uv
UV_VENV  = $(UV) venv -q --allow-existing --python "$$($(PYTHON) -c 'import sys; print(sys.executable)')" $(VENV) && \
           $(UV) pip install -q --python $(BIN)/python --offline --no-index --find-links '$(WHEELHOUSE)' -e '.[test]' pip

$(STAMP): pyproject.toml
	@if [ -n "$(UV)" ] && [ -n "$(WHEELHOUSE)" ] && { test -x '$(UV)' || $(UV_GET) 2>/dev/null || \
	    { $(PYTHON) -m pip download -q -d '$(WHEELHOUSE)' uv 2>/dev/null && $(UV_GET) 2>/dev/null; }; } && \
	    { $(UV_VENV) 2>/dev/null || { echo "make venv: filling $(WHEELHOUSE)" && \
	      $(PYTHON) -m pip download -q -d '$(WHEELHOUSE)' pip 'setuptools>=77' wheel '.[test]' 2>/dev/null && $(UV_VENV); }; }; \
	then echo "make venv: installed from $(WHEELHOUSE) by $(UV)"; else $(MAKE) --no-print-directory pip-venv; fi
	@touch $(STAMP)

# the same venv by pip alone (make UV= venv, or where uv cannot be had)
.PHONY: pip-venv
pip-venv:
	@test -x $(BIN)/python || $(PYTHON) -m venv --without-pip $(VENV)
	@$(BIN)/python -c "import pip" 2>/dev/null || { [ -n "$(WHEELHOUSE)" ] && $(BOOTSTRAP) 2>/dev/null; } || \
	  $(BIN)/python -m ensurepip --default-pip >/dev/null
	@# the venv's own pip when it can install an editable pyproject project (pip ≥ 22; upgrading costs ~5 s)
	@$(BIN)/python -c "import pip, sys; sys.exit(int(pip.__version__.split('.')[0]) < 22)" || \
	  $(BIN)/python -m pip install -q --no-compile --upgrade pip
	@if [ -n "$(WHEELHOUSE)" ] && { $(OFFLINE) 2>/dev/null || { echo "make venv: filling $(WHEELHOUSE)" && \
	    $(BIN)/python -m pip download -q -d '$(WHEELHOUSE)' pip 'setuptools>=77' wheel '.[test]' 2>/dev/null && $(OFFLINE); }; }; \
	then echo "make venv: installed from $(WHEELHOUSE)"; \
	else echo "make venv: not from a wheelhouse; $(PIP_INSTALL) -e '.[test]'" && $(PIP_INSTALL) -e '.[test]'; fi


venv: $(STAMP)

## make test: the fast test suite (under 5 minutes on 2 cores)
test: $(STAMP)
	$(PYTEST) -q -m "not slow"

## make test-slow: the tests marked slow
test-slow: $(STAMP)
	$(PYTEST) -q -m slow; rc=$$?; if [ $$rc -eq 5 ]; then echo "no slow tests"; exit 0; fi; exit $$rc

test-all: $(STAMP)
	$(PYTEST) -q

## make test-pythons: a smoke test (import, TOML, read, fit, zero dynamics) under each Python of
## PYTHONS that this machine has (python3.10 or a pyenv 3.10.x …), in its own .venv-X.Y
PYTHONS ?= 3.10 3.12
test-pythons:
	@for v in $(PYTHONS); do \
	  py=""; for c in $$(command -v python$$v) $$(ls -d $${PYENV_ROOT:-$$HOME/.pyenv}/versions/$$v*/bin/python$$v 2>/dev/null); do \
	    if $$c -c pass 2>/dev/null; then py=$$c; break; fi; done; \
	  if [ -z "$$py" ]; then echo "test-pythons: no python$$v on this machine, not tested"; continue; fi; \
	  if [ ! .venv-$$v/.installed-stamp -nt pyproject.toml ]; then \
	    $$py -m venv .venv-$$v && .venv-$$v/bin/python -m pip install -q -e . && touch .venv-$$v/.installed-stamp || exit 1; fi; \
	  .venv-$$v/bin/python tests/python_smoke.py || exit 1; \
	done

## make bench: benchmarks, ratios against in-process baselines -> benchmarks/RESULTS.md
bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

## make report: the whole pipeline on sample_data/ with the settings in pipelines/
include pipelines/report.mk

clean:
	rm -rf build report

distclean: clean
	rm -rf $(VENV)
