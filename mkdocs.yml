site_name: gpom
site_description: Bayesian occupancy maps from range sensors with uncertain inputs (Gaussian processes)
docs_dir: docs
strict: true
hooks:
  - mkdocs_hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: false
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - User guide:
      - Installing: guide/install.md
      - Mapping a log: guide/mapping.md
      - Querying a model: guide/query.md
      - "Growing a map: update, continue, merge, replay": guide/online.md
      - Options and config files: guide/options.md
      - "Outputs: ROS, QGIS, Python": guide/outputs.md
      - The Python API: guide/python.md
      - Many cores and Dask: guide/parallel.md
      - 3-D maps: 3d.md
      - Exploration: explore.md
  - How it works:
      - The method, step by step: architecture.md
      - Calibration: calibration.md
      - Quadrature: quadrature.md
      - "Shared pose errors": shared_errors.md
      - Dense logs and split tiles: dense.md
      - How a map grows: growth.md
      - "Semantic maps: classes anywhere": semantic.md
  - Benchmarks: benchmarks.md
  - API reference:
      - api/index.md
      - The map: api/mapper.md
      - Running a log (pipeline): api/pipeline.md
      - Logs and files (io): api/io.md
      - Poses: api/poses.md
      - Settings (config): api/config.md
      - Exploration: api/explore.md
      - Evaluation and baselines: api/evaluation.md
