# The manual: `make docs` builds it with `mkdocs build --strict` (a broken link or a page
# missing from the nav fails the build, and `make test` runs the same build first).
site_name: valverig
site_description: Supervisory software of a hydraulic HIL test rig for quarter-turn valve actuators
docs_dir: docs
site_dir: site
# the screenshot script is a tool, not a page
exclude_docs: |
  tools/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Overview: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Using the rig:
      - REST guide: rest-api.md
      - Test types and metrics: test-types.md
      - Criteria, checks and verdicts: criteria.md
      - The browser and the exports: frontend.md
      - Campaigns and robustness: campaigns.md
      - Command line: cli.md
      - Scripts and CI: scripting.md
  - Running a lab:
      - Worker, CAN and safety: worker.md
      - Deployment: deployment.md
  - The model:
      - Physics as implemented: model.md
      - The model against the paper: physics-study.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md

validation:
  nav:
    omitted_files: warn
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
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details
  # Mermaid diagrams are drawn by the Material theme from a custom fence; the build needs
  # no network
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
