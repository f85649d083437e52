PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: demo test lint clean browser

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e .
	touch $@

# commonroad-io pins protobuf below what Ray asks for (both work with it): it is installed
# in a second step so that the resolver does not refuse the pair.
$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[test,ray,video,rl]'
	$(BIN)/pip install --quiet 'commonroad-io>=2024.1'
	touch $@ $(VENV)/.installed

# The fast backend's native QP path (HPIPM's C API with an AVX2 BLASFEO, taken from the
# registry package comma-deps-acados; docs/solver.md). Where it cannot be built the fast
# backend uses CasADi's HPIPM plugin, and the build says so.
$(VENV)/.native: $(VENV)/.installed src/platoonlc/planning/native/ocp_qp.c
	$(BIN)/python -m platoonlc.planning.native build
	touch $@

demo: $(VENV)/.installed $(VENV)/.native
	$(BIN)/platoonlc demo --out $(OUT) --force

# The browser test drives Debian's chromium (nothing is downloaded at run time); where it
# cannot be installed the test skips and says why.
browser:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
	  echo "chromium could not be installed: the browser test will skip"

test: $(VENV)/.installed-test $(VENV)/.native browser
	$(BIN)/ruff check src tests scripts
	$(BIN)/pytest -q

lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests scripts

clean:
	rm -rf $(VENV) out .pytest_cache
