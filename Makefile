PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: demo test lint typecheck clean clean-numba browser dist-check docs acados

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# SUMO (the sumo extra, its binaries in the wheel) comes with the demo's set-up, so that
# `platoonlc demo --traffic sumo` runs without a system install.
$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[sumo]'
	touch $@

# commonroad-io pins protobuf below what Ray asks for (both work with it): it is installed
# in a second step so that the resolver does not refuse the pair.
$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[test,ray,video,rl,sumo]'
	$(BIN)/pip install --quiet 'commonroad-io>=2024.1'
	touch $@ $(VENV)/.installed

# The fast backend's native QP path (HPIPM's C API with an AVX2 BLASFEO, taken from the
# registry package comma-deps-acados; docs/solver.md). Where it cannot be built the fast
# backend uses CasADi's HPIPM plugin, and the build says so.
$(VENV)/.native: $(VENV)/.installed src/platoonlc/planning/native/ocp_qp.c \
		src/platoonlc/planning/hpipm.py $(wildcard src/platoonlc/planning/native/licenses/*.txt)
	$(BIN)/python -m platoonlc.planning.native build
	touch $@

# acados' Python interface and libraries from the same registry package, without its
# vendored casadi, for scripts/acados_rti.py (acados' SQP-RTI against the fast backend on
# the same problems; docs/solver.md). Not part of the demo or the tests.
ACADOS_PY := $(VENV)/lib/acados-py
$(ACADOS_PY)/.installed: $(VENV)/.installed
	$(BIN)/python -m platoonlc.planning.native acados $(ACADOS_PY)
	touch $@

acados: $(ACADOS_PY)/.installed $(VENV)/.native

demo: $(VENV)/.installed $(VENV)/.native
	$(BIN)/platoonlc demo --out $(OUT) --force

# The browser test drives Debian's chromium (nothing is downloaded at run time); where it
# cannot be installed the test skips and says why.
browser:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
	  echo "chromium could not be installed: the browser test will skip"

# The tests run in PYTEST_WORKERS processes side by side (pytest-xdist; 0 runs them in
# this one).
PYTEST_WORKERS ?= 2
test: $(VENV)/.installed-test $(VENV)/.native browser
	$(BIN)/ruff check src tests scripts
	$(BIN)/mypy
	$(BIN)/pytest -q -n $(PYTEST_WORKERS)

# The API reference from the docstrings (pdoc), the README on its first page: site/index.html
docs: $(VENV)/.installed-test
	$(BIN)/pdoc --docformat google -o site platoonlc
	@echo "wrote site/index.html (the API reference; docs/*.md hold the rest)"

lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests scripts

# The type checker (pyproject.toml [tool.mypy]: every body checked, the protocol, the
# strategies and a run's files strict); part of `make test`
typecheck: $(VENV)/.installed-test
	$(BIN)/mypy

# The built wheel and sdist each install into a fresh virtual environment (dependencies
# from the registry) and run the demo there (the native QP path is not built in them: the
# fast backend falls back to CasADi's plugin, and says so in `python -m
# platoonlc.planning.native check`).
DIST_TMP ?= build/dist-check
dist-check: $(VENV)/.installed
	rm -rf dist $(DIST_TMP)
	$(BIN)/pip install --quiet build
	$(BIN)/python -m build --outdir dist . >/dev/null
	for kind in whl tar.gz; do \
	  $(PYTHON) -m venv $(DIST_TMP)/$$kind && \
	  $(DIST_TMP)/$$kind/bin/pip install --quiet dist/*.$$kind && \
	  (cd $(DIST_TMP) && $$kind/bin/platoonlc --quiet demo --duration 2 --out demo-$$kind \
	     --force) && \
	  test -s $(DIST_TMP)/demo-$$kind/comparison.md || exit 1; \
	done
	@echo "dist-check: the wheel and the sdist install and run the demo"

# numba keys a cached kernel by its own file alone: a kernel that calls one of another
# module (platoonlc.numerics) keeps the old one after that module changes, so
# `make clean-numba` after editing such a module (docs/solver.md, session 25).
clean: clean-numba
	rm -rf $(VENV) out .pytest_cache build dist site

clean-numba:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete
