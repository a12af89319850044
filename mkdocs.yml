# The LieSub manual: `make docs` builds it into site/; `make test` runs `mkdocs build --strict`,
# so a broken link, a missing anchor or a docstring the API pages cannot render fails.
site_name: LieSub
site_description: Lie group subdivision of keyed rigid-body animation in Blender, and a numpy library
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: blue grey
      accent: deep orange

nav:
  - Getting started: index.md
  - Refining keys: refining.md
  - Control poses: controls.md
  - Fitting dense motion:
      - Fitting dense motion: fitting.md
      - Captures and rigs: captures.md
      - Noise and the tolerance: noise.md
      - The model chosen (Auto): model.md
  - Batch and farms:
      - The batch command: batch.md
      - Farms (Open Job Description, command lists): farm.md
  - Python API: api.md
  - The schemes and the paper: paper.md
  - Speed:
      - Speed: speed.md
      - Speed of the fit: speed-fit.md
      - Speed at Blender's I/O floor: speed-io.md
  - Developing LieSub: developing.md

exclude_docs: |
  hooks/

hooks:
  - docs/hooks/options_table.py

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - md_in_html
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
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
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            heading_level: 3
