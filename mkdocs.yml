site_name: gp-rhc
site_description: RHC-UCRL's theory made checkable with Gaussian-process dynamics
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_signature_annotations: true
            separate_signature: true
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
nav:
  - Quickstart: index.md
  - Concepts: concepts.md
  - Theory: theory.md
  - Experiments:
      - Overview: experiments/index.md
      - 1. Theory-faithful RKHS world: experiments/theory_rkhs.md
      - 2a. Pendulum (GP form): experiments/pendulum.md
      - 2b. Pendulum (paper's code setting): experiments/pendulum_paper_code.md
      - 3. CartPole: experiments/cartpole.md
      - 4. Misaligned adversaries: experiments/misaligned.md
      - 5. Lane merge: experiments/lane_merge.md
      - 6. Ablations: experiments/ablations.md
      - 7. Rates: experiments/rates.md
  - Extending: extending.md
  - API reference: api.md
