site_name: mecjax
site_description: Differentiable JAX simulator of a four-wheeled mecanum robot, and identification of its physical parameters
docs_dir: docs
site_dir: site
strict: true
validation:
  anchors: warn
  unrecognized_links: warn
hooks:
  - docs/hooks/sphinx_roles.py
  - docs/hooks/notebooks.py  # executes the example notebooks at every build
exclude_docs: |
  hooks/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The command line: command-line.md
  - The models:
      - Overview: models.md
      - The rigid-body model: rigid_body_model.md
  - Identification:
      - Overview: identification.md
      - Recording data on a real robot: recording-data.md
      - Your robot (bags and CSV logs): your-robot.md
      - The identification study: identification_study.md
  - Examples:
      - Batch simulation: examples/batch_simulation.ipynb
      - Identification walkthrough: examples/identification.ipynb
      - Trajectory optimisation: examples/trajectory_optimisation.ipynb
      - Model-predictive control: examples/mpc.ipynb
      - Policy learning: examples/policy_learning.ipynb
      - The paper's study: examples/paper_study.ipynb
  - Performance: performance.md
  - FAQ: faq.md
  - API reference:
      - Parameters: api/parameters.md
      - Kinematics: api/kinematics.md
      - Dynamics and models: api/dynamics.md
      - Integration and rollout: api/rollout.md
      - Set trajectories: api/trajectories.md
      - The paper's study: api/reproduction.md
      - Recordings and simulated data: api/recordings.md
      - Identification: api/identification.md
      - Sharding over devices: api/sharding.md
  - Changelog: changelog.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocs-jupyter:
      include: ["examples/*.ipynb"]
      # docs/hooks/notebooks.py executes the notebooks (in parallel, with a
      # check that no cell failed) and hands the executed copies to this plugin.
      execute: false
      include_source: true  # copies the executed notebook next to its page
      cache: false  # the pages change with the library, not only with the notebooks
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            merge_init_into_class: true
