# primo — two entry points: `make demo` and `make test`.
# Both create .venv with Python 3.12 if it is missing and install into it the exact dependency
# set the suite was run with (requirements.lock, hash-checked), then primo itself (editable).
# setuptools' "Editable installation" notice is filtered: it warns that folders named like the
# packages shadow them, and in this layout the folders are the packages.

VENV := .venv
PY := $(VENV)/bin/python
PIP := PIP_DISABLE_PIP_VERSION_CHECK=1 $(PY) -m pip
# python3.12 on PATH, else a pyenv-installed 3.12 (pyenv's shim refuses when 3.12 is not global).
PYTHON312 ?= $(shell for p in python3.12 $(HOME)/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12; do \
	$$p -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1 && echo $$p && break; done)
OUT ?= out/demo
# pytest-xdist processes for `make test` (whole test files per process: module fixtures run once).
TEST_WORKERS ?= 2

# `make lock` resolves pyproject.toml's ranges (extras dev, dask) plus pip and the build backend
# as the package index stood on LOCK_DATE (uv's --exclude-newer), so the same command gives the
# same file on any day. To upgrade: `make lock LOCK_DATE=YYYY-MM-DD`, `make test`, and commit the
# new date here together with requirements.lock (README, "Dependencies").
LOCK_DATE ?= 2026-12-20
UV_VERSION := 0.13.8
LOCK_EXTRA := pip\nsetuptools>=77  \# the build backend: primo installs with --no-build-isolation\n

# The numerics-heavy modules, run under every OpenBLAS kernel this CPU can execute (test-cpus).
NUMERICS_TESTS := tests/test_contact.py tests/test_contact_qp.py tests/test_projectors.py \
	tests/test_dynghc.py tests/test_pidc.py tests/test_pidc_fast.py tests/test_linalg.py \
	tests/test_kinematic_forest.py tests/test_linearization.py tests/test_objectives.py \
	tests/test_pidc_fused.py tests/test_dynghc_fused.py tests/test_joint_pd.py tests/test_batched_goals.py tests/test_batched_costs.py \
	tests/test_shaped_pidc.py tests/test_shaped_pidc_controller.py tests/test_shaped_linearization.py \
	tests/test_anymal_foot_lift.py tests/test_hand_regrasp.py tests/test_tidy_task_inertia.py tests/test_shaped_tick_reuse.py \
	tests/test_forest_series.py tests/test_kept_runs.py

.PHONY: demo test test-slow test-cpus bench lint lock mutation regress-full clean

$(VENV)/.installed: pyproject.toml requirements.lock
	@test -n "$(PYTHON312)" || (echo "error: python3.12 not found (drake 1.58 needs Python >= 3.12)" >&2; exit 1)
	@test -x $(PY) || { echo "primo: creating $(VENV) with $(PYTHON312)"; $(PYTHON312) -m venv $(VENV); }
	@echo "primo: installing the locked dependencies (requirements.lock)"
	@$(PIP) install --quiet --require-hashes --no-deps -r requirements.lock
	@echo "primo: installing primo into $(VENV) (editable)"
	@PYTHONWARNINGS="ignore:Editable installation:UserWarning" \
		$(PIP) install --quiet --no-deps --no-build-isolation -e .
	@echo "primo: compiling the numba kernels (once; numba caches them next to the sources)"
	@OPENBLAS_NUM_THREADS=1 $(PY) -m primo.diagrams.precompile --workers $(TEST_WORKERS)
	@touch $@

demo: $(VENV)/.installed
	@echo "primo: running the demo (primo simulate lwr_joint_motion --out $(OUT))"
	@$(VENV)/bin/primo simulate lwr_joint_motion --out $(OUT)

test: $(VENV)/.installed
	@# the layers (pyproject.toml, [tool.importlinter]): all output on a broken contract
	@out=$$($(VENV)/bin/lint-imports --no-cache 2>&1) || { echo "$$out"; exit 1; }; \
		echo "$$out" | grep -E "KEPT|Contracts:"
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-slow: $(VENV)/.installed
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -m slow

# A developer tool, not CI: the numerics-heavy modules once per OpenBLAS kernel this CPU supports
# (Prescott always; Haswell and Zen need AVX2; SkylakeX needs AVX-512).
test-cpus: $(VENV)/.installed
	@set -e; flags=$$(grep -m1 '^flags' /proc/cpuinfo); kernels=Prescott; \
	case " $$flags " in *" avx2 "*) kernels="$$kernels Haswell Zen";; esac; \
	case " $$flags " in *" avx512f "*) kernels="$$kernels SkylakeX";; esac; \
	for kernel in $$kernels; do \
		echo "primo: OPENBLAS_CORETYPE=$$kernel"; \
		OPENBLAS_CORETYPE=$$kernel OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider $(NUMERICS_TESTS); \
	done

# The full-length suite against its golden metrics (the regression suite runs in `make test`).
regress-full: $(VENV)/.installed
	OPENBLAS_NUM_THREADS=1 $(VENV)/bin/primo batch run full --workers 2 --out out/batch/full
	$(VENV)/bin/primo batch compare analysis/golden/full.yaml out/batch/full

bench: $(VENV)/.installed
	$(VENV)/bin/primo bench

lint: $(VENV)/.installed
	$(PY) -m ruff check systems diagrams models analysis tests

# A developer tool, not CI: the mutation score of the kernels and controllers (tests/mutation/run.py;
# about 1 h on 2 cores for the default sample). cosmic-ray gets its own venv so that .venv keeps
# exactly the locked set. MUTATION_ARGS, e.g. "--modules projectors --sample 0".
COSMIC_RAY_VERSION := 8.9.0
MUTATION_ARGS ?=
mutation: $(VENV)/.installed
	@test -x .venv-mutation/bin/python || $(PYTHON312) -m venv .venv-mutation
	@PIP_DISABLE_PIP_VERSION_CHECK=1 .venv-mutation/bin/python -m pip install --quiet cosmic-ray==$(COSMIC_RAY_VERSION)
	.venv-mutation/bin/python tests/mutation/run.py $(MUTATION_ARGS)

lock: $(VENV)/.installed
	@$(PIP) install --quiet uv==$(UV_VERSION)
	@printf '$(LOCK_EXTRA)' | $(VENV)/bin/uv pip compile - pyproject.toml --quiet \
		--extra dev --extra dask --universal --python-version 3.12 --generate-hashes \
		--exclude-newer $(LOCK_DATE) --custom-compile-command "make lock" -o requirements.lock
	@echo "primo: requirements.lock resolved as of $(LOCK_DATE)"

clean:
	rm -rf $(VENV) .venv-mutation out build *.egg-info
