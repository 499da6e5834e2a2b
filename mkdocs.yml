site_name: lift3d_rl
site_description: Lift3D (CVPR 2025) as a TorchRL environment-and-trainer composition.
docs_dir: docs
# tests/test_docs_build.py builds this site with --strict: every warning is an error
strict: true
theme:
  name: mkdocs
hooks:
  - docs/hooks/api_pages.py
exclude_docs: |
  hooks/
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight:
      use_pygments: false
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            show_submodules: true
            docstring_style: google
            show_source: false
            show_root_heading: false
            members_order: source
            filters: ["!^_"]
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Environments and transforms: envs.md
  - Demonstrations: demonstrations.md
  - Models: models.md
  - Training: training.md
  - Evaluation: evaluation.md
  - Robustness: robustness.md
  - Scale out: scale-out.md
  - Real robots: real-robots.md
  - Deploy and serve: deploy.md
  - Lift3D in LeRobot: lerobot.md
  - Comparing runs: comparing-runs.md
  - Differences from the official code: official-differences.md
  - Reference run: reference-run.md
  # filled by docs/hooks/api_pages.py: every results/<date>-<name>.md, newest first
  - Results: results/index.md
  # filled by docs/hooks/api_pages.py: one page per package and top-level module
  - API reference: []
