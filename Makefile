# Set-up and the README's commands. Every target installs what it needs.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed-stamp
# Extras installed into the venv. lstm = torch==2.13.0 for the LSTM baseline: on these
# machines a local CPU build; elsewhere drop it (EXTRAS=dev) or install a CPU torch first.
EXTRAS ?= dev,lstm
# Two Stan generations are tested (docs/toolchain.md, "Stan versions"): this venv has
# cmdstanpy 1.3 and builds with Stan 2.35 (the installed httpstan 4.13.0); the second one
# has cmdstanpy 2 and builds with Stan 2.39 (httpstan 4.17.0's C++ parts, fetched into the
# build cache by `pystanfldcrf toolchain --install 2.39`).
CMDSTANPY1 ?= cmdstanpy>=1.3,<2
CMDSTANPY2 ?= cmdstanpy==2.0.0
VENV2   ?= .venv-stan2
PY2      = $(VENV2)/bin/python
STAMP2   = $(VENV2)/.installed-stamp
# The tests that drive Stan (FLDCRF, multi-label, NUTS, log_prob, the CLI), run under both.
STAN_TESTS = tests/test_toolchain.py tests/test_stan_generations.py tests/test_fldcrf_stan.py \
             tests/test_multilabel_stan.py tests/test_bayes.py tests/test_stan_json.py \
             tests/test_fldcrf_sample_weight.py tests/test_cli_fit.py tests/test_cli_predict.py

.PHONY: venv venv2 demo test test-stan2 lint readme docs

venv: $(STAMP)
venv2: $(STAMP2)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# setuptools reports every editable install of a package-dir layout with an
	@# "Editable installation" note (information only); the filter keeps the install quiet.
	PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip install -q -e ".[$(EXTRAS)]" \
	    "$(CMDSTANPY1)"
	touch $(STAMP)

$(STAMP2): pyproject.toml
	$(PYTHON) -m venv $(VENV2)
	$(PY2) -m pip install -q --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation" $(PY2) -m pip install -q -e ".[dev]" \
	    "$(CMDSTANPY2)"
	touch $(STAMP2)

# The README's main job.
demo: $(STAMP)
	$(VENV)/bin/pystanfldcrf demo

TEST_WORKERS ?= auto
# The README's test command (also what .ci/run calls). The tests run in parallel on every
# core (pytest-xdist; TEST_WORKERS=1 runs them in one process); tests/conftest.py compiles
# the Stan programs first, two at a time.
# Then the Stan tests again under Stan 2.39 + cmdstanpy 2 (test-stan2).
test: $(STAMP) $(STAMP2)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pystanfldcrf toolchain --install 2.39
	PYSTANFLDCRF_STAN_VERSION=2.35 $(VENV)/bin/pystanfldcrf toolchain --build
	PYSTANFLDCRF_STAN_VERSION=2.35 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile
	$(VENV)/bin/mkdocs build --strict -q
	$(MAKE) test-stan2

test-stan2: $(STAMP) $(STAMP2)
	$(VENV2)/bin/pystanfldcrf toolchain --install 2.39 --build
	PYSTANFLDCRF_STAN_VERSION=2.39 PYSTANFLDCRF_OTHER_GENERATION=$(abspath $(PY)) \
	    $(PY2) -m pytest -q -n $(TEST_WORKERS) --dist loadfile $(STAN_TESTS)

# The documentation site (user guide + API reference from the docstrings) into site/,
# offline; open site/index.html. Warnings are errors, as in `make test`.
docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict -q
	@echo "site/index.html"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# The README's "Results at a glance" table, from the committed reports' results.json files.
readme: $(STAMP)
	$(PY) -m pystanfldcrf.cli.readme
