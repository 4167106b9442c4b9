# The documentation site: `mkdocs build --strict` (CI: tests/test_docs_site.py) or
# `mkdocs serve`; pages under docs/, the API reference from the docstrings.
site_name: wetdem
site_description: 2D DEM of wetting-induced collapse of granular fills, as a batch service for parameter sweeps
docs_dir: docs
strict: true
exclude_docs: |
  conftest.py
  __init__.py
  __pycache__/
theme:
  name: material
  font: false            # no web fonts fetched: the site reads offline
  features:
    - navigation.sections
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            members_order: source
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Installation: install.md
  - Using wetdem:
      - Running experiments and the spec: spec.md
      - Results, figures and exports: results.md
      - The batch service: service.md
      - Security and limits: security.md
      - Deployment: deployment.md
      - Scripting the engine: scripting.md
  - The science:
      - The model: model.md
      - Model choices: model-choices.md
      - Reproducing the paper: paper.md
      - Convergence: convergence.md
      - Verification: verification.md
  - Performance: performance.md
  - Reference:
      - API: api.md
      - Layout: layout.md
