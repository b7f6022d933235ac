site_name: hyriso_jax
site_description: Simulation and passivity-based task-space control of hybrid rigid-soft robots in JAX
repo_name: hyriso_jax
docs_dir: docs
strict: true

validation:
  nav:
    omitted_files: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

hooks:
  - docs/hooks/performance.py
  - docs/hooks/study.py
  - docs/hooks/rst_roles.py

exclude_docs: |
  hooks/
  figures/*.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_if_no_docstring: true
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 1

nav:
  - Getting started: index.md
  - Modelling conventions: conventions.md
  - The paper's equations in the code: equations.md
  - Controllers: controllers.md
  - Config reference: config.md
  - Sweeps, tuning and solvers: sweeps.md
  - Performance: performance.md
  - The reproduction study: study.md
  - Beyond the paper: gallery.md
  - Design decisions: design.md
  - API reference:
      - hyriso_jax.robot: api/robot.md
      - hyriso_jax.arc: api/arc.md
      - hyriso_jax.kinematics: api/kinematics.md
      - hyriso_jax.dynamics: api/dynamics.md
      - hyriso_jax.parameters: api/parameters.md
      - hyriso_jax.spatial_robot: api/spatial_robot.md
      - hyriso_jax.spatial_kinematics: api/spatial_kinematics.md
      - hyriso_jax.spatial_dynamics: api/spatial_dynamics.md
      - hyriso_jax.plant: api/plant.md
      - hyriso_jax.references: api/references.md
      - hyriso_jax.subtasks: api/subtasks.md
      - hyriso_jax.disturbances: api/disturbances.md
      - hyriso_jax.controllers: api/controllers.md
      - hyriso_jax.simulation: api/simulation.md
      - hyriso_jax.solvers: api/solvers.md
      - hyriso_jax.metrics: api/metrics.md
      - hyriso_jax.uncertainty: api/uncertainty.md
      - hyriso_jax.batch: api/batch.md
      - hyriso_jax.sweep: api/sweep.md
      - hyriso_jax.cluster: api/cluster.md
      - hyriso_jax.gains: api/gains.md
      - hyriso_jax.objective: api/objective.md
      - hyriso_jax.tune: api/tune.md
      - hyriso_jax.programs: api/programs.md
      - hyriso_jax.config: api/config.md
      - hyriso_jax.toml_io: api/toml_io.md
      - hyriso_jax.runner: api/runner.md
      - hyriso_jax.paper: api/paper.md
      - hyriso_jax.study: api/study.md
      - hyriso_jax.gallery: api/gallery.md
      - hyriso_jax.xla_flags: api/xla_flags.md
