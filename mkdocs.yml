# The documentation site: the user guide (docs/*.md) and an API reference generated from
# the numpydoc docstrings. `make docs` builds it into site/ offline; `make test` builds it
# with warnings as errors (mkdocs build --strict).
site_name: pystanfldcrf
site_description: Pedestrian intention prediction with Factored Latent-Dynamic CRFs, trained with Stan
docs_dir: docs
site_dir: site
use_directory_urls: false
theme:
  name: mkdocs
  navigation_depth: 3
nav:
  - Home: index.md
  - User guide:
      - Installing: installation.md
      - Using the model: usage.md
      - The model's definitions: fldcrf-model.md
      - Command line and reports: reports.md
      - The simulated NTU experiment: simulated.md
      - "Simulated set: features beyond the paper": simulated-features.md
      - The JAAD protocol: jaad.md
      - The WACV 2021 crossing benchmark: benchmark.md
      - The paper's published figures: paper-results.md
      - Dask cluster: dask.md
      - Stan toolchain: toolchain.md
      - Layout: layout.md
  - API reference:
      - Estimators: api/estimators.md
      - Features: api/features.md
      - Evaluation: api/evaluation.md
      - LSTM baseline: api/baselines.md
      - Stan toolchain: api/toolchain.md
validation:
  # the guide links to the reports and code of the repository, outside docs/: those are
  # checked by tests/test_readme.py (every relative link resolves), not by mkdocs
  not_found: info
  unrecognized_links: info
  anchors: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # "." first: griffe reads the sources of this checkout; features/ is the package
          # installed as pystanfldcrf.features (a package-dir mapping griffe cannot follow)
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
