# fstdyn: `make run` and `make test` set up the local virtual environment on first use.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
XSTAMP := $(VENV)/.xarray-stamp
OUT    ?= results
# One BLAS thread: the dense solves here are small, and a threaded OpenBLAS on a shared
# 2-core machine made them up to 10× slower. Simulations and dynamic optimisations also set it
# themselves at run time (runtime/core/threads.py), for scripts and the CLI outside make.
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: setup run test test-all bench convergence clean

# The build requirements of pyproject.toml ([build-system]) go into the environment itself and
# the package is built there (--no-build-isolation): pip's separate build environment took 3 s
# of each clean install.
# Byte-compiled by compileall on every core rather than by pip one file at a time (the
# installed packages are about 500 MB, CasADi's half of it), leaving out the packages' own test
# folders (a quarter of the compile time) and pip and setuptools, which nothing here imports
# (2 s more). Left to compile on first import instead, the first
# `make run` took 15 s longer (53.7 s against 36.7 s, paired), though `make test` was faster.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-compile "setuptools>=77" wheel
	$(PY) -m pip install --quiet --disable-pip-version-check --no-compile --no-build-isolation -e ".[test]"
	$(PY) -m compileall -q -j 0 -x '/tests?/|/site-packages/(pip|setuptools|pkg_resources)/' $(VENV)/lib > /dev/null
	touch $(STAMP)

# The optional xarray/NetCDF export and its tests (make test-all)
$(XSTAMP): $(STAMP)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-compile --no-build-isolation -e ".[test,xarray]"
	$(PY) -m compileall -q -j 0 -x '/tests?/|/site-packages/(pip|setuptools|pkg_resources)/' $(VENV)/lib > /dev/null
	touch $(XSTAMP)

setup: $(STAMP)

# Table 4 cases 1 and 4 on the default four-car run, and their comparison (the paper's
# headline result); the default model is generated on first use, saved results are reused.
run: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/fstdyn compare case1 case4 --out $(OUT)

# make test: the fast tier, every piece of the model and the tool once (tests marked slow left
# out, see pyproject.toml); make test-all: everything, with the optional xarray export. Warnings
# are errors in both. Two processes, one per core; tests/conftest.py keeps the tests that share
# a generated model in one process, so that each model is generated once.
test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -q -m "not slow" -n 2 --dist loadgroup

test-all: $(XSTAMP)
	MPLBACKEND=Agg $(PY) -m pytest -q -n 2 --dist loadgroup

# The JSON report, then docs/performance.md rendered from it (the page is never edited by hand),
# the target values of the earlier report BEFORE beside the new ones.
BEFORE ?= docs/bench-2026-12-18c.json
bench: $(STAMP)
	MPLBACKEND=Agg $(PY) -m fstdyn.runtime.bench --out $(OUT)/bench.json
	$(PY) -m fstdyn.runtime.bench --from $(OUT)/bench.json --markdown docs/performance.md \
	    --before $(BEFORE)

# make convergence: case 4 at 215 to 1290 rail modes, every band against the finest (about 5
# minutes once the models exist; generating the largest takes a few minutes and several GB),
# rendered into docs/convergence.md.
convergence: $(STAMP)
	MPLBACKEND=Agg $(PY) -m fstdyn.runtime.study.convergence --out $(OUT)/convergence.json \
	    --markdown docs/convergence.md

clean:
	rm -rf $(OUT) .pytest_cache
	find generated -mindepth 1 -maxdepth 1 -type d ! -name __pycache__ -exec rm -rf {} +
