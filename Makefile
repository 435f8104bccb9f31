# Every target creates .venv and installs the project into it on first use.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-fast bench generate check build clean venv

# The exact versions tested are in constraints.txt; pyproject.toml states the supported ranges.
$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet -c constraints.txt -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

# The main job: regenerate (cached by input hash), build the C libraries, print a table per model,
# then run the VSA-II feedback-linearization, gravity, collision and estimation scenarios (out/).
demo: $(STAMP)
	$(BIN)/python codegen.py generate
	$(BIN)/python codegen.py build
	$(BIN)/python codegen.py summary
	$(BIN)/python -m runtime demo --out out

# Everything CI runs: the generated code is fresh, then the whole test suite (slow tests included).
test: $(STAMP)
	$(BIN)/python codegen.py check
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_runtime.py
	$(BIN)/python bench/bench_gravity.py
	$(BIN)/python bench/bench_estimation.py
	$(BIN)/python bench/bench_arms.py

generate: $(STAMP)
	$(BIN)/python codegen.py generate

check: $(STAMP)
	$(BIN)/python codegen.py check

build: $(STAMP)
	$(BIN)/python codegen.py build

clean:
	-$(BIN)/python codegen.py clean
	rm -rf $(VENV) .pytest_cache out
