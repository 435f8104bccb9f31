# Every target creates .venv and installs the project into it on first use.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-fast bench generate check build clean venv mutation docs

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

# Everything CI runs: the generated code is fresh, the built-in libraries compiled (one compiler per core; else
# both workers would wait on each other's compiles while collecting), then the whole test suite (slow tests
# included), in WORKERS processes (pytest-xdist; a test file stays on one worker, so module fixtures are built once).
WORKERS ?= 2
test: $(STAMP)
	$(BIN)/python codegen.py check
	$(BIN)/python codegen.py build -q
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadfile --durations=20

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_runtime.py
	$(BIN)/python bench/bench_gravity.py
	$(BIN)/python bench/bench_estimation.py
	$(BIN)/python bench/bench_arms.py
	$(BIN)/python bench/bench_callpath.py
	$(BIN)/python bench/bench_spatial.py
	$(BIN)/python bench/bench_studies.py
	$(BIN)/python bench/bench_loops.py
	$(BIN)/python bench/bench_mujoco.py
	$(BIN)/python bench/bench_fmu.py

# The documentation site (docs/, mkdocs.yml) into site/, warnings as errors (mkdocs build --strict): a broken
# link, a missing anchor or an API reference to a name the sources lack fails. The `docs` extra (also in `test`).
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

generate: $(STAMP)
	$(BIN)/python codegen.py generate

check: $(STAMP)
	$(BIN)/python codegen.py check

build: $(STAMP)
	$(BIN)/python codegen.py build

clean:
	-$(BIN)/python codegen.py clean
	rm -rf $(VENV) .pytest_cache out

# Mutation testing of the hand-written laws with mutmut 3 (setup.cfg [mutmut] picks the files and the fast
# tests); not part of `make test`, about 20 minutes on 2 cores. MUTATE names the mutated functions (fnmatch
# on mutmut's mutant names); the counts and every mutant not killed go to bench/mutation.md, below its
# hand-written explanations. mutants/ (mutmut's working copy) is removed afterwards.
MUTATE := 'runtime.collision.x*CompliantObstacle*torque*' 'runtime.collision.x*MomentumResidual*reset*' \
	'runtime.collision.x*MomentumResidual*value*' 'runtime.collision.x*MomentumResidual*update*' \
	'runtime.collision.x_first_order_filter*' 'runtime.collision.x_continuous_residual*' \
	'runtime.collision.x*CollisionReaction*__call__*' \
	'runtime.estimation.x*KinematicKalmanFilter*variance*' 'runtime.estimation.x*KinematicKalmanFilter*update*' \
	'runtime.estimation.x*FlexibilityResidual*__init__*' 'runtime.estimation.x*FlexibilityResidual*update*' \
	'runtime.estimation.x*SecondOrderResidual*__init__*' 'runtime.estimation.x*SecondOrderResidual*update*' \
	'runtime.estimation.x*RLS*update*' 'runtime.estimation.x*OddPolynomial*regressor*' \
	'runtime.estimation.x*OddPolynomial*derivatives*' 'runtime.estimation.x*Separable*' \
	'symbolic.derive.gravity.x_cancellation_law*' 'symbolic.derive.gravity.x_closed_form_positions*' \
	'symbolic.derive.gravity.x_state_from_positions*' 'symbolic.derive.control.x_*' \
	'symbolic.derive.lie.x_lie_derivative*' 'symbolic.derive.lie.x_derive*'

mutation: $(STAMP)
	$(BIN)/pip install --quiet -e ".[mutation]"
	rm -rf mutants
	start=$$(date +%s); $(BIN)/mutmut run --max-children 2 $(MUTATE) > /dev/null; \
	$(BIN)/python tests/mutation/report.py bench/mutation.md $(BIN)/mutmut $$(( $$(date +%s) - start )) $(MUTATE)
	rm -rf mutants
	@grep "^Last run" bench/mutation.md
