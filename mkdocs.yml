# The docs site: `mkdocs build --strict` (tox -e lint runs it; a broken link, a page missing
# from the nav or a malformed docstring fails it). Needs the `docs` extra of pyproject.toml.
site_name: trajset-bench
site_description: Reproducibility suite for motion prediction with trajectory sets (Boulton, Grigore, Wolff).
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  # docs/changelog.md includes CHANGELOG.md from the repository root.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started:
      - Install and the CLI: install.md
      - Datasets: datasets.md
      - Adding a method: adding-a-method.md
  - Evaluation:
      - Protocols and metrics: protocols.md
      - Rasters: rasters.md
      - Trajectory sets: trajectory-sets.md
      - Learned methods and training: training.md
  - Results:
      - Tables, figures and the run store: tables.md
      - Clusters, launchers and the cost up front: cluster.md
      - Tolerances: tolerances.md
      - Leaderboards and compare: leaderboards.md
      - Uncertainty: uncertainty.md
      - The off-road investigation: off-road.md
      - Benchmarks: benchmarks.md
  - Trust:
      - Reliability guarantees: reliability.md
      - CI and the nightly job: ci.md
      - Nightly subsets: nightly.md
      - ScenarioNet: scenarionet.md
  - Project:
      - Layout and layering: layout.md
      - API reference: api.md
      - Changelog: changelog.md
