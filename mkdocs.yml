site_name: piezoviz
site_description: Real-time visualisation and telemetry for benches of rotating mobile piezorobots
repo_name: piezoviz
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
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - User guide:
      - Benches and the rendezvous: benches.md
      - The live view: live-view.md
      - Recordings and review: recordings.md
      - Figures: figures.md
      - Closed loop: closed-loop.md
      - The lab page: lab.md
      - A secure bench network: secure.md
      - CAN: can.md
  - For board builders:
      - The bench protocol: protocol.md
      - What the bench guarantees: guarantees.md
      - Testing a real board: real-board.md
  - Internals:
      - How piezoviz is built: architecture.md
      - API reference:
          - api/index.md
          - planner: api/planner.md
          - transports: api/transports.md
          - piezoviz: api/piezoviz.md
  - Benchmarks: benchmarks/index.md
