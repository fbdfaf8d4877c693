# The documentation site: `mkdocs build --strict` (the `docs` extra installs mkdocs,
# mkdocs-material and mkdocstrings[python]). Pages are docs/*.md; the API reference
# (docs/api/) is generated from the docstrings by mkdocstrings. Links in the pages are
# repository paths: docs/_hooks.py maps them onto the site (benchmarks/RESULTS.md becomes
# the page benchmarks.md) and refuses any that leave the repository.
site_name: freehorizon
site_description: Infinite-horizon nonlinear optimal control by free-final-time iLQR
docs_dir: docs
strict: true

theme:
  name: material
  font: false           # no web fonts: the site needs nothing from outside itself
  features:
    - navigation.sections
    - content.code.copy

extra:
  generator: false      # no "Made with" link out of the site

hooks:
  - docs/_hooks.py

exclude_docs: |
  _hooks.py
  _griffe.py
  report/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false   # Args state shapes and meaning; the signature carries the types
            extensions:
              - docs/_griffe.py
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Tutorial, your own system: tutorial.md
  - Solver and horizon search: solver.md
  - The car (Table I): car.md
  - Theory, measured: theory.md
  - MPC and the closed loop: mpc.md
  - MuJoCo systems: mujoco.md
  - Guarantees: guarantees.md
  - Architecture: architecture.md
  - Parameters: parameters.md
  - Benchmark log: benchmarks.md
  - Design decisions: decisions.md
  - API reference:
      - freehorizon: api/index.md
      - Problem and System: api/problem.md
      - ilqr (FH-OCP): api/ilqr.md
      - horizon (AC-OCP): api/horizon.md
      - policy: api/policy.md
      - simulate: api/simulate.md
      - mpc: api/mpc.md
      - lqr: api/lqr.md
      - batch: api/batch.md
      - systems: api/systems.md
