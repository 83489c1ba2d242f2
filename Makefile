# Quick start:  make demo   |   make test   |   make docs
# They find a Python >= 3.12 (override with PYTHON=...), make .venv and install.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs

.PHONY: demo test test-slow bench lint docs clean

$(STAMP): pyproject.toml
	@py="$$(tools/find-python)" || exit 1; \
	  if [ ! -x "$(PY)" ] || ! "$(PY)" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then \
	    rm -rf "$(VENV)"; echo "creating $(VENV) with $$py ($$("$$py" --version))"; "$$py" -m venv "$(VENV)"; fi
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[afm,test,fast,dask,gp]"
	@$(PY) -c 'import arviz, sys; v = tuple(int(p) for p in arviz.__version__.split(".")[:2]); \
	  sys.exit(0 if v >= (1, 3) else f"arviz {arviz.__version__} installed; bayes_ves needs arviz >= 1.3")'
	@touch $(STAMP)

# the documentation's tools (extra "docs"), on top of the project and its extras
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e ".[docs]"
	@touch $(DOCS_STAMP)

demo: $(STAMP)
	$(VENV)/bin/bayes-ves demo --out demo-output

# the suite on two processes (pytest-xdist; --dist worksteal: a process that runs out of tests takes
# some of the other's, so one slow file does not leave a core idle - 8.1 min against 11.1 with loadfile;
# a module's fixtures may then be made on both processes); plain `python -m pytest` runs it on one
test: $(STAMP)
	$(PY) -m pytest -n 2 --dist worksteal

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(PY) -m pip install --quiet ruff && $(PY) -m ruff check bayes_ves tests examples benchmarks docs

# HTML documentation in docs/_build/html (warnings are errors; the gallery's examples are run)
docs: $(DOCS_STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) demo-output build *.egg-info docs/_build docs/auto_examples docs/gen docs/sg_execution_times.rst

# the package as a user installs it: sdist and wheel built, the wheel installed (not editable) into a fresh
# venv, bayes-ves demo and import bayes_ves run from outside the source tree (tools/wheel-check)
.PHONY: wheel-check
wheel-check: $(STAMP)
	tools/wheel-check $(PY)
