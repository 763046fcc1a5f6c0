site_name: biaxdem
site_description: 2D periodic biaxial-box DEM, element tests, and the Magnanimo-Luding constitutive model
repo_name: biaxdem
docs_dir: docs
strict: true
# drafts that helpers leave for placement are not pages (yet)
exclude_docs: |
  _incoming/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Getting started: index.md
  - Examples: examples.md
  - Command line and outputs: cli.md
  - Physics: physics.md
  - Validation:
      - Does the model predict?: validation.md
      - Model variants: model-variants.md
  - Friction: friction.md
  - Parameter studies: studies.md
  - Service:
      - The service: service.md
      - Security model: security.md
  - Performance: performance.md
  - The compiled kernel: kernel.md
  - Testing: testing.md
  - API reference:
      - api/index.md
      - Configuration: api/config.md
      - Simulation: api/simulation.md
      - Model and identification: api/model.md
      - Experiments and studies: api/experiment.md
      - Errors: api/errors.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
