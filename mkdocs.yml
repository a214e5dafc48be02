site_name: gridnav
site_description: Reinforcement-learning robot navigation on grids, the Wang et al. (2024) study reproduced in one command
repo_name: gridnav
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  measured/**/*.md
  studies/configs/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The world and the information rule: world.md
  - Learners and their defaults: learners.md
  - Reproducing the paper: reproducing.md
  - The map suite: suite.md
  - Smooth paths: smooth-paths.md
  - Beyond the paper: beyond.md
  - One navigator for every map: navigator.md
  - Speed: speed.md
  - On a Ray cluster: cluster.md
  - Examples: examples.md
  - CLI reference: cli.md
  - API reference: api.md
  - Studies:
      - studies/index.md
      - DQN's greedy snapshots: studies/suite-dqn.md
      - PPO's step size annealed: studies/suite-ppo.md
      - Count bonus and exploration: studies/suite-exploration.md
      - Belief potential and relabelling: studies/suite-belief.md
      - n-step targets: studies/nstep.md
      - Defaults that scale with the map: studies/scaling.md
      - DQN against Stable-Baselines3: studies/dqn-vs-sb3.md
      - Turn cost and warm-up: studies/smoothness-turn-cost.md
      - Late collisions: studies/smoothness-late-collisions.md
      - Bump escape: studies/smoothness-bump-escape.md
      - Exploration with the escape: studies/smoothness-exploration.md
      - "The navigator's act rule": studies/navigator-act.md
  - Architecture: architecture.md
  - Contributing: contributing.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
hooks:
  - tools/mkdocs_hooks.py
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - admonition
  - pymdownx.details
  - pymdownx.superfences
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
