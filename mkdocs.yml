# The docs site: `pip install -e ".[docs]" && mkdocs build --strict` (CI builds it so, warnings
# being errors). The command-line and mechanism-file references are generated at build time
# from the parsers and from derive.mechfile_schema by tools/docs_hooks.py.
site_name: apfc
site_description: Adaptive pure force control, from symbols to simulation
theme:
  name: readthedocs
  navigation_depth: 3
docs_dir: docs
strict: true
hooks:
  - tools/docs_hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            separate_signature: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your own mechanism: tutorials/own-mechanism.md
      - Robots with n joints: tutorials/n-joints.md
      - Your robot from a URDF: tutorials/urdf.md
      - Your own control law: tutorials/own-law.md
      - "From simulation to hardware": tutorials/hardware.md
      - Studies, sweeps and Monte Carlo: tutorials/studies.md
      - Stability before simulation: tutorials/stability.md
  - How-to: how-to.md
  - Reference:
      - Mechanism files: reference/mechanism-file.md
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - Run outputs: reference/outputs.md
      - What apfc refuses: reference/refusals.md
  - Explanation:
      - Layout: explanation/layout.md
      - The paper, read closely: explanation/paper.md
      - The mathematics, as decided: explanation/mathematics.md
      - How contact events are located: explanation/events.md
      - One door for every command: explanation/door.md
      - Tests: explanation/tests.md
  - Benchmarks: benchmarks.md
  - Open work: open-work.md
