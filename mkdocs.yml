site_name: jaxabc
site_description: JAX-accelerated, vectorised Artificial Bee Colony path planning for unmanned surface vehicles
repo_name: jaxabc
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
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
              warn_missing_types: false
              warn_unknown_params: false  # "a, b: ..." documents two parameters at once
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 3
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Coordinates: conventions.md
  - Command line: cli.md
  - Scene and result files: files.md
  - Tutorials:
      - Currents: tutorials/currents.md
      - Moving obstacles: tutorials/movers.md
      - Ocean data: ocean.md
      - Refinement with optax: tutorials/refinement.md
      - Notebooks: tutorials/notebooks.md
  - The algorithm: algorithm.md
  - Benchmarks: benchmarks.md
  - API reference: api.md
