site_name: invoc
site_description: Inverse optimal control for deterministic continuous-time nonlinear systems
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}

# Strict mode turns every warning into an error. What warns (and so fails):
# a link to a page or file that does not exist, a link to a missing anchor,
# a nav entry without a file, an unresolved cross-reference to the API, a
# docstring mkdocstrings cannot render. What does not: a page under docs/
# that is not (yet) in the nav (`omitted_files: info`), so a new docs/*.md
# file from another issue builds (and is reachable by search) before it has
# its place in the nav.
validation:
  nav:
    omitted_files: info
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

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
  - pymdownx.superfences
  - pymdownx.inlinehilite

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - gen-files:
      scripts:
        - tools/gen_reference.py
        - tools/gen_gallery.py
        - tools/gen_cli.py
  - literate-nav:
      nav_file: SUMMARY.md
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            # reST math and cross-reference roles of the docstrings, as Markdown
            extensions: [tools/griffe_rst.py]
            docstring_section_style: table
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            show_submodules: false
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - "Tutorial: your own system": tutorial/your-own-system.md
  - IOC methods:
      - methods/index.md
      - Residual: methods/residual.md
      - Errors-in-variables: methods/eiv.md
      - Mombaur et al.: methods/mombaur.md
      - Abbeel and Ng: methods/abbeel-ng.md
      - Ratliff et al.: methods/ratliff.md
      - Discrete time: methods/discrete.md
  - Forward solvers:
      - solvers/index.md
      - Collocation: solvers/collocation.md
      - Indirect: solvers/indirect.md
      - Riccati: solvers/riccati.md
      - DDP, iLQR, direct (discrete time): solvers/ddp.md
  - Applications:
      - applications/index.md
      - Quadrotor: quadrotor.md
  - Observations and the command line: observations.md
  - Command line reference: cli.md
  - Results:
      - Gallery: gallery.md
      - Chapter 2 reproduced: results/README.md
      - "Chapter 3: the Kirchhoff rod": results/chapter-3.md
      - "Chapter 4: walking paths": results/walking.md
  - Technical notes:
      - The residual method: residual.md
      - Errors-in-variables: eiv.md
      - The three prior methods: prior_methods.md
      - Discrete time, DDP and iLQR: discrete.md
      - "Scale: Dask clusters": scale.md
      - Misprints: misprints.md
      - One vocabulary (option names): vocabulary.md
      - Measured choices (defaults): measured-choices.md
  - API reference: reference/
  - Writing these pages: contributing-docs.md
