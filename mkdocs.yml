# The documentation site: `make docs` (mkdocs build --strict into site/). Sources under docs/; the API reference
# is rendered from the docstrings by mkdocstrings (static analysis with griffe: nothing is imported or compiled).
site_name: compliant-codegen
site_description: Symbolic derivation and code generation of controllers for robots with compliant actuation
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _*
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2

nav:
  - Home: index.md
  - Getting started:
      - Install: getting-started/install.md
      - Your first actuator: getting-started/first-actuator.md
      - Your first robot from a URDF: getting-started/first-robot.md
  - Tutorials:
      - tutorials/index.md
      - Under the hood (derivation notebooks): tutorials/under-the-hood.md
  - User guide:
      - What it does: guide/what-it-does.md
      - Generated functions: guide/generated-functions.md
      - Simulate and control: guide/runtime.md
      - Linearization and python-control: guide/linearization.md
      - Gravity cancellation and PD (ch. 7): guide/gravity.md
      - Collision detection (ch. 8): guide/collision.md
      - Stiffness estimation (ch. 9): guide/estimation.md
      - Built-in models: guide/built-in-models.md
      - Use it in your own project: guide/own-project.md
      - Define your own actuator: guide/own-actuator.md
      - Optimal control: guide/optimal-control.md
      - CLI reference: guide/cli.md
      - Reliability: guide/reliability.md
      - Units and provenance: guide/units.md
      - Multi-dof arms: guide/arms.md
      - Spatial arms from URDF: guide/urdf-arms.md
      - MuJoCo: guide/mujoco.md
  - Thesis results: thesis-results.md
  - Studies: studies.md
  - C API and deployment:
      - c-api/index.md
      - The generated C in your own loop: c-api/realtime-loop.md
      - Export an FMU: c-api/fmu.md
  - API reference:
      - api/index.md
      - generated (model functions): api/generated.md
      - runtime (simulate, controllers): api/runtime.md
      - runtime.collision: api/collision.md
      - runtime stiffness estimation: api/estimation.md
      - runtime.control_systems: api/control-systems.md
      - runtime.studies: api/studies.md
      - runtime.mujoco: api/mujoco.md
      - symbolic.models: api/models.md
      - symbolic.spatial: api/spatial.md
  - Architecture: architecture.md
  - Changelog: changelog.md
