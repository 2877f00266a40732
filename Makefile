# Two commands set up and run everything on a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The suite runs on this many pytest-xdist workers (`make test TEST_WORKERS=auto`: one per core), each
# torch process on one thread: on 2 cores the whole suite took about two thirds of its serial time (README).
# worksteal: a worker that runs out of tests takes half of another's queue. The default (load) hands each
# worker a fixed first chunk, which with the slow tests first (tests/conftest.py does so only under worksteal)
# gave one worker all of them.
TEST_WORKERS ?= 2
PYTEST := OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

.PHONY: demo test test-fast lint bench clean vulkan

$(BIN)/fvrs: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	# torch 2.13.0 first, on its own: the CPU build; a bare `torch` would pull a multi-GB CUDA build.
	$(BIN)/pip install --quiet "torch==2.13.0"
	$(BIN)/pip install --quiet -e ".[test,ray,panda]"
	touch $(BIN)/fvrs

demo: $(BIN)/fvrs
	$(BIN)/fvrs run push --example easy --agents 2 --rollouts 30 --eval-every 10 --test-episodes 5

test: $(BIN)/fvrs
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(PYTEST)

# The same checks without the tests marked slow (end-to-end CLI runs, training, kill and resume, rendering):
# for development; `make test` and CI run all.
test-fast: $(BIN)/fvrs
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(PYTEST) -m "not slow"

lint: $(BIN)/fvrs
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(BIN)/fvrs
	$(BIN)/fvrs bench env && $(BIN)/fvrs bench shaping && $(BIN)/fvrs bench plan && $(BIN)/fvrs bench learn

clean:
	rm -rf $(VENV) runs .pytest_cache

# Optional: a CPU Vulkan device (Mesa 25 lavapipe from Debian bookworm-backports) for `fvrs video`
# on machines without a GPU. Debian 12's own Mesa 22 is too old for SAPIEN's renderer.
vulkan:
	echo "deb http://deb.debian.org/debian bookworm-backports main" > /etc/apt/sources.list.d/bookworm-backports.list
	apt-get update -qq
	DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1
