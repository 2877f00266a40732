# Two commands set up and run everything on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test lint bench clean

$(BIN)/fvrs: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	# torch 2.13.0 first, on its own: the CPU build; a bare `torch` would pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet "torch==2.13.0"
	$(BIN)/pip install --quiet -e ".[test,ray]"
	touch $(BIN)/fvrs

demo: $(BIN)/fvrs
	$(BIN)/fvrs demo push --example paper

test: $(BIN)/fvrs
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: $(BIN)/fvrs
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(BIN)/fvrs
	$(BIN)/fvrs bench env && $(BIN)/fvrs bench shaping && $(BIN)/fvrs bench plan && $(BIN)/fvrs bench learn

clean:
	rm -rf $(VENV) runs .pytest_cache
