# fopidlab: `make run` and `make test` need nothing but python3 (>= 3.10) on a fresh clone.
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test bench paper lint report layers

# (Re)install when pyproject.toml changes; the venv itself is created once.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || python3 -m venv $(VENV)
	$(BIN)/python -m pip install -e '.[dev]'
	@# compile the simulation kernel once, into numba's cache beside the source: a first command is then fast
	$(BIN)/fopidlab bench --population 2 > /dev/null
	@# and what the test suite compiles beyond it (the kernel's variant for its nonlinearity plug-in, ~35 s
	@# CPU): `make test` then compiles nothing, and its two workers never compile one variant at once
	$(BIN)/python tests/warm_kernels.py
	@# and pytest's assertion-rewritten test modules, into tests/__pycache__ (git-ignored): rewriting the ~80
	@# test modules costs each `make test` worker ~5 s CPU of its collection (3.5 s instead of 8-9 s)
	PYTHONDONTWRITEBYTECODE= $(BIN)/pytest -q --collect-only -p no:xdist > /dev/null \
	  || echo "fopidlab: pytest --collect-only failed (make test shows why); the install itself is done" >&2
	touch $@

## run: the main job, the PID tuning study (Dakua & Pati Tables 6-7) -> runs/backlash_pid/ (resumes)
run: $(STAMP)
	$(BIN)/fopidlab run configs/backlash_pid.yaml --jobs 2

## report: one HTML page of the main job's run folder (after `make run`) -> runs/backlash_pid/report.html
report: $(STAMP)
	$(BIN)/fopidlab report runs/backlash_pid

## test: the fast test suite (slow paper runs are excluded by pyproject's addopts), on 2 pytest-xdist workers;
## the modules marked xdist_group (module-scoped fixtures, shared cases) each stay on one worker; prints the
## 20 slowest tests (docs/performance.md, "The test suite's speed"). Bytecode is written even where the
## environment sets PYTHONDONTWRITEBYTECODE (this machine's shells do): without the cached, assertion-rewritten
## test modules every worker, console-script test and joblib worker compiles its modules again. BLAS on one
## thread per worker (as joblib's workers are): two workers on two cores, a BLAS thread pool only spins
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 \
	  $(BIN)/pytest -q -n 2 --dist loadgroup --durations=20

## bench: kernel throughput on the paper's PID and FOPID loops, then docs/benchmarks.md and its plots: the
## kernel against scipy and python-control on the same loop, cost vs population, horizon, Oustaloup N, modes
## and workers (a few minutes)
bench: $(STAMP)
	$(BIN)/fopidlab bench --repeats 3
	$(BIN)/python docs/benchmarks.py

## paper: slow paper-reproduction tests, the full PID + FOPID tuning studies (Tables 6-10; each prints its
## wall_s; a rerun resumes, so time a fresh run after rm -rf runs/backlash_pid runs/backlash_fopid), then
## every other config in configs/ (outputs under runs/)
TUNING_CONFIGS := configs/backlash_pid.yaml configs/backlash_fopid.yaml
paper: $(STAMP)
	$(BIN)/pytest -q -m slow || [ $$? -eq 5 ]
	set -e; for c in $(TUNING_CONFIGS); do $(BIN)/fopidlab run "$$c" --jobs 2; done
	set -e; for c in $(filter-out $(TUNING_CONFIGS),$(wildcard configs/*.yaml)); do $(BIN)/fopidlab run "$$c"; done

## lint: ruff and mypy on the package (rules and settings in pyproject.toml), then the layering check below
## (no import circle, no module over 800 lines, no module name in two packages)
lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/mypy fopidlab && python3 tools/check_layers.py fopidlab

## layers: the package's layering (tools/check_layers.py, stdlib only): import circles (module-level, inside
## functions and through importlib), modules over 800 lines, a module name used in two packages; exit 1 on any.
## Part of `make lint` (and tests/test_check_layers.py holds it in `make test`)
layers:
	python3 tools/check_layers.py fopidlab
