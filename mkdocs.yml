site_name: ScanQC
site_description: Open 3D scan registration and metrology
repo_name: scanqc
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.pkgnames]
          options:
            show_source: false
            docstring_style: numpy
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
nav:
  - Home: index.md
  - Guides:
      - Web UI: guide/ui.md
      - REST API: guide/api.md
      - Alignment: guide/align.md
      - Stitching: guide/stitch.md
      - Inspection: guide/inspect.md
      - Fitting: guide/fit.md
      - Comparison: guide/compare.md
      - LiDAR odometry: guide/odometry.md
      - RGB-D: guide/rgbd.md
      - Production: guide/production.md
      - Library: guide/library.md
  - Reference:
      - CLI: reference/cli.md
      - REST: reference/rest.md
      - Library: reference/library.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
not_in_nav: |
  /images/**
exclude_docs: |
  hooks.py
