site_name: asrl
site_description: Reinforcement learning with several auxiliary rewards at once (ASR, TRPO, PPO, A2C, ACER, LSRH, ensembles)
repo_name: asrl
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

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
  - Getting started:
      - Install: getting-started/install.md
      - Quick start: getting-started/quickstart.md
      - Your first own task: getting-started/own-task.md
  - User guide:
      - Multi-reward envs and potentials: guide/envs-and-potentials.md
      - Configs and presets: guide/configs-and-presets.md
      - Run folders: guide/run-folders.md
      - Sweeps and Ray: guide/sweeps-and-ray.md
      - Reports and the paper's claims: guide/reports.md
      - Evaluation and GIFs: guide/evaluation.md
      - TensorBoard: guide/tensorboard.md
      - Reproducibility: guide/reproducibility.md
  - Algorithms:
      - Which to use: algorithms/index.md
      - TRPO and LSRH: algorithms/trpo-lsrh.md
      - ASR: algorithms/asr.md
      - PPO: algorithms/ppo.md
      - A2C: algorithms/a2c.md
      - ACER: algorithms/acer.md
      - Ensembles: algorithms/ensembles.md
  - API reference:
      - Overview: reference/index.md
      - Models: reference/models.md
      - Configs: reference/configs.md
      - Environments: reference/envs.md
      - Experiments: reference/experiments.md
      - Callbacks and evaluation: reference/callbacks.md
      - Kernels and math: reference/kernels.md
  - Benchmarks:
      - Overview: benchmarks/index.md
      - asrl against SB3: benchmarks/vs-sb3.md
      - Defaults of asrl train: benchmarks/defaults.md
      - Column scaling study: benchmarks/scaling-study.md
      - paper-classic: benchmarks/paper-classic.md
      - zoo-classic: benchmarks/zoo-classic.md
      - First learning runs: benchmarks/classic-learning.md
      - games-small: benchmarks/games-small.md
      - Continuous actions: benchmarks/continuous.md
      - FLOP and env-step bounds: benchmarks/bounds.md
      - Throughput: benchmarks/throughput.md
      - ASR update cost: benchmarks/asr-overhead.md
      - Bootstrap calibration: benchmarks/bootstrap-calibration.md
      - Hints of unknown quality: benchmarks/hints.md
  - Design:
      - Architecture: design/architecture.md
      - Decisions and readings of the paper: design/decisions.md
  - Changelog: changelog.md
