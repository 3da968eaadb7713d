# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it in the suite).
site_name: pycontrol
site_description: High-precision contour control of a two-link servo arm
repo_url: ""
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - User guide:
      - Getting started: getting-started.md
      - The command line: cli.md
      - The Python API: api.md
      - Scenarios: scenarios.md
      - Learning and when to trust it: learning.md
      - Table 1 and the paper's network: table1.md
      - Logs of a real arm: logs.md
      - Error measures: measures.md
      - Objective trajectories: trajectories.md
      - FMUs and SSP: fmus.md
      - FMUs on other platforms: platforms.md
      - Sweeps: sweeps.md
      - Sweeps on a cluster: clusters.md
      - The cache and reproducibility: cache.md
      - Your own arm: own-arm.md
      - Plants the model does not describe: unmodeled.md
      - The arm's parameters: arm-parameters.md
      - Tools: tools.md
  - API reference:
      - pycontrol: reference/pycontrol.md
      - plant: reference/plant.md
      - model: reference/model.md
      - motion: reference/motion.md
      - learning: reference/learning.md
      - control: reference/control.md
      - experiment: reference/experiment.md
      - export: reference/export.md
      - foundation: reference/foundation.md
  - Design:
      - Layout and layering: design.md
      - The paper's misprints: paper-notes.md
  - Benchmarks: benchmarks.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
