site_name: dr_qp
site_description: >-
  Model-free deformable-object manipulation with a diminishing-rigidity Jacobian,
  in the paper's pseudo-inverse form and as least-squares QPs through qpsolvers.
docs_dir: docs
strict: true

exclude_docs: |
  generated/*.md
  gen_figures.py
  _hooks/

hooks:
  - docs/_hooks/sphinx_roles.py

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

nav:
  - Home: index.md
  - Install: install.md
  - Quickstart: quickstart.md
  - Theory: theory.md
  - The QP formulations: qp.md
  - Solvers: solvers.md
  - Your own pipeline: pipeline.md
  - Models: models.md
  - The folding experiment: folding.md
  - Scenarios and the engine: scenarios.md
  - The field's coverage tasks: tasks.md
  - The fold in the browser: web.md
  - Gymnasium environment: gym.md
  - Benchmarks: benchmarks.md
  - Sweeps: sweeps.md
  - A real robot and camera: robot.md
  - Sensing: sensing.md
  - Troubleshooting: troubleshooting.md
  - How to cite: cite.md
  - API reference:
      - api/index.md
      - Controller: api/controller.md
      - Input checks: api/inputs.md
      - Tick builder: api/tick_builder.md
      - Named models: api/named_models.md
      - Tick: api/tick.md
      - Models: api/models.md
      - Bandits: api/bandits.md
      - Arms: api/arms.md
      - Formulations: api/formulations.md
      - Constrained QP: api/constrained.md
      - Equation (2) over a tick: api/blend.md
      - QP runner: api/qp_runner.md
      - QP scaling: api/scaling.md
      - Least squares: api/least_squares.md
      - Limits: api/limits.md
      - Terms: api/terms.md
      - Objective: api/objective.md
      - Configuration: api/config.md
      - Jacobian: api/jacobian.md
      - Stretching: api/stretching.md
      - Diagnostics: api/diagnostics.md
      - Collision: api/collision.md
      - Shapes: api/shapes.md
      - Proximity queries: api/proximity_queries.md
      - Symmetry task: api/symmetry.md
      - Coverage: api/coverage.md
      - Sensing noise: api/noise.md
      - Sensing: api/sensing.md
      - Noise and gain estimates: api/estimates.md
      - Unseen points: api/unseen.md
      - Geometry: api/geometry.md
      - QP building and solving: api/qp.md
      - Errors: api/errors.md
      - Lazy imports: api/lazy.md
      - The harness (dr_qp_sim):
          - api/harness/index.md
          - Experiment: api/harness/experiment.md
          - Engine and scenarios: api/harness/engine.md
          - Gymnasium environment: api/harness/gym_env.md
          - Scripted user: api/harness/user.md
          - Cloth and rope: api/harness/cloth.md
          - Sweeps: api/harness/sweep.md
          - Sensing and camera: api/harness/sensing.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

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
            docstring_options:
              # a few Args entries document two parameters on one line ("rows, cols: ...");
              # griffe would warn that no such parameter exists
              warn_unknown_params: false
              warn_missing_types: false
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
