site_name: flexsim
site_description: A testbed for robust control of flexible-link robot arms
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Physics and validation: physics.md
  - The rig: rig.md
  - Synthesis: synthesis.md
  - Controllers: controllers.md
  - Input shaping: shaping.md
  - Your controller, your policy: environment.md
  - Evaluation and clusters: evaluation.md
  - Architecture: architecture.md
  - Command line: cli.md
  - API reference: api.md
  - Benchmark results: results.md
  - Changelog: changelog.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 3
            members_order: source
exclude_docs: |
  hooks.py
