# `make demo` and `make test` each build .venv and install the project on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean native

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The simulation's hot modules compiled with mypyc (mmt.common.native): rebuilt only when a
# source changed. Without a C compiler everything still runs, in pure Python, slower.
native: $(STAMP)
	$(BIN)/mmt-native build --if-stale || echo "make: the compiled build failed: pure Python"

demo: native
	$(BIN)/mmt-demo $(DEMO_ARGS)

test: native
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -ra

lint: $(STAMP)
	$(BIN)/ruff check .

bench: native
	$(BIN)/python -m bench

clean:
	-test -x $(BIN)/mmt-native && $(BIN)/mmt-native clean
	rm -rf $(VENV) runs .pytest_cache build
