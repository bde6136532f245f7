site_name: scr_mj
site_description: >-
  A MuJoCo physics benchmark for social robot navigation: CrowdNav's scenes and policies and
  SCR (human-empowerment-driven RL) as dm_control tasks.
docs_dir: docs
# Everything the site needs ships with the packages: no web fonts, no remote assets, no
# network at build time.
theme:
  name: material
  font: false
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow
  palette:
    - scheme: default
      primary: deep orange
      toggle: {icon: material/brightness-4, name: Dark mode}
    - scheme: slate
      primary: deep orange
      toggle: {icon: material/brightness-7, name: Light mode}
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
extra_css:
  - stylesheets/extra.css
exclude_docs: |
  *.py
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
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
      handlers:
        python:
          paths: ["."]
          options:
            extensions: ["docs/griffe_package_dirs.py:PackageDirs"]
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            filters: public
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tasks and physics: tasks.md
  - ORCA and its fidelity: orca.md
  - Human models and reactions: human-models.md
  - Policies and training: policies.md
  - SCR and the paper's tables: scr.md
  - Evaluation and metrics: evaluation.md
  - Batched simulation: batch.md
  - Gymnasium and Stable-Baselines3: gym.md
  - Results over seeds: seeds.md
  - Videos: videos.md
  - Interactive simulator and study: interactive.md
  - Reliability: reliability.md
  - Speed: speed.md
  - Changelog: changelog.md
  - API reference:
      - Tasks: api/tasks.md
      - Policies: api/policies.md
      - Evaluation: api/evaluation.md
      - Batched simulation: api/batch.md
      - Gymnasium: api/gym.md
      - Training: api/training.md
      - Rendering: api/rendering.md
      - Interactive: api/interactive.md
