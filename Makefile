# Set-up and the README's commands. Every target installs what it needs.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed-stamp
# Extras installed into the venv. lstm = torch==2.13.0 for the LSTM baseline: on these
# machines a local CPU build; elsewhere drop it (EXTRAS=dev) or install a CPU torch first.
EXTRAS ?= dev,lstm

.PHONY: venv demo test lint readme docs

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# setuptools reports every editable install of a package-dir layout with an
	@# "Editable installation" note (information only); the filter keeps the install quiet.
	PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip install -q -e ".[$(EXTRAS)]"
	touch $(STAMP)

# The README's main job.
demo: $(STAMP)
	$(VENV)/bin/pystanfldcrf demo

# The README's test command (also what .ci/run calls).
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pystanfldcrf toolchain --build
	$(PY) -m pytest -q
	$(VENV)/bin/mkdocs build --strict -q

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
