site_name: helilab
site_description: Coordinated tracking control of fleets of laboratory helicopters
docs_dir: docs
exclude_docs: |
  hooks/
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}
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
            extensions: [docs/hooks/sphinx_roles.py:SphinxRoles]
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Using helilab:
      - Experiment files: experiment-files.md
      - Vehicles and parameter sets: vehicles.md
      - Conventions: conventions.md
      - Designs and their math: designs.md
      - Controllers and estimators: controllers.md
      - Simulation: simulation.md
      - Sweeps and tuning: sweeps-tuning.md
      - Centralized against decentralized, fairly: fair-comparison.md
      - Identification: identification.md
      - Dashboard, export and replay: dashboard-export-replay.md
      - Dashboard safety: dashboard-safety.md
  - The bus and real rigs:
      - The bus: bus.md
      - Safety: safety.md
      - Bus safety: bus-safety.md
      - Security: security.md
      - Real rigs: real-rigs.md
      - Drivers: drivers.md
      - First flight: first-flight.md
      - Input limits: input-limits.md
  - Extending helilab: extending.md
  - Performance: performance.md
  - API reference:
      - Overview: api/index.md
      - vehicles: api/vehicles.md
      - designs: api/designs.md
      - fleet: api/fleet.md
