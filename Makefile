# riskrl -- `make reproduce-figures` (main job) and `make test` work from a clean clone.
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
CORE    := $(VENV)/.installed-core
STAMP   := $(VENV)/.installed
# pytest-xdist processes for `make test`: both cores, and one more to fill the fault tests' waits
TEST_WORKERS ?= 3
# The package versions benchmarks/golden.txt was recorded with (data outputs depend on them)
CONSTRAINTS ?= .ci/constraints.txt
PIN     := $(if $(CONSTRAINTS),-c $(CONSTRAINTS))

.PHONY: install test test-fast test-sb3 lint format bench golden golden-update suite-check reproduce-figures clean

# riskrl and its core dependencies: all that `make reproduce-figures` needs.
$(CORE): pyproject.toml $(CONSTRAINTS)
	@command -v $(PY) >/dev/null 2>&1 || { echo "need $(PY) (set PY=python3)"; exit 1; }
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(PIN) -e .
	@touch $(CORE)

# The test, lint and optional extras (gym, dist) on top, for `make test` and the rest.
$(STAMP): $(CORE)
	$(BIN)/pip install -q $(PIN) -e '.[dev,gym,dist]'
	@touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m tests.warm_jit  # compile the kernels once, not in every worker
	$(BIN)/pytest -q -n $(TEST_WORKERS)

test-fast: $(STAMP)
	$(BIN)/python -m tests.warm_jit
	$(BIN)/pytest -q -n $(TEST_WORKERS) -m "not slow"

# The sb3 extra (Stable-Baselines3 and torch, large: not part of `make install`) and its tests only.
test-sb3: $(STAMP)
	$(BIN)/pip install -q $(PIN) -e '.[dev,gym,sb3]'
	$(BIN)/pytest -q -n 0 -m sb3 tests/test_sb3.py tests/test_examples.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run

# Every output of a fixed command set against benchmarks/golden.txt (data exactly, figures by
# pixel statistics); needs only the core install.
golden: $(CORE)
	$(BIN)/python -m benchmarks.golden

golden-update: $(CORE)
	$(BIN)/python -m benchmarks.golden --update

# Re-solve every optimum of the benchmark suite of record and re-derive its version (~1-3 min).
suite-check: $(CORE)
	$(BIN)/riskrl suite check experiments/suites/riskrl-bench-v1

reproduce-figures: $(CORE)
	$(BIN)/python -m riskrl.pipelines.reproduce

clean:
	rm -rf $(VENV) results/*/ .pytest_cache
