site_name: symreward
site_description: Evolved reward shaping for RL by genetic programming, trained fast on CPUs.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
exclude_docs: |
  gen_reference.py
  __pycache__/
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide:
      - Installing: guide/install.md
      - Commands and the Python API: guide/usage.md
      - How it works: guide/how-it-works.md
      - Configs and presets: guide/configs.md
      - Where the thesis is silent: guide/thesis-choices.md
      - Experiments: guide/experiments.md
      - Environments: guide/environments.md
      - Backends: guide/backends.md
      - Tracking, baselines, the search language: guide/tracking.md
  - Reference:
      - Commands: reference/commands.md
      - Config keys: reference/config.md
      - Guarantees: reference/guarantees.md
  - Results: results.md
  - Measurements: measurements.md
  - Measurement log: log.md
  - Design: design.md
  - Development: development.md
