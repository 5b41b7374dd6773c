# The documentation site: `mkdocs serve` (http://127.0.0.1:8000) or `mkdocs build --strict`.
# The reference pages (CLI, matrix keys, records schema) are generated at build time by
# docs/hooks/reference.py; nothing generated is written into docs/.
site_name: intact-matrix
site_description: INTACT world-model experiments, reproducibly, from a laptop to a cluster.
docs_dir: docs
site_dir: site   # git-ignored
strict: true
use_directory_urls: true

exclude_docs: |
  hooks/
  __pycache__/

hooks:
  - docs/hooks/reference.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            heading_level: 2
            warn_unknown_params: false

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  # `--8<-- "matrices/laptop.yaml"` includes a shipped file as it is; a missing one fails
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - From a laptop matrix to a cluster: tutorials/laptop-to-cluster.md
      - Search, then confirm: tutorials/search-then-confirm.md
      - Bringing your own episode table: tutorials/own-episode-table.md
      - Adding a task: tutorials/adding-a-task.md
      - Adding a planner: tutorials/adding-a-planner.md
      - Adding a job kind: tutorials/adding-a-job-kind.md
  - Guides:
      - The matrix language: guides/matrix-language.md
      - Running, watching, resuming: guides/running.md
      - Querying results: guides/results.md
      - Reproducibility and numerics: guides/reproducibility.md
      - Going to a cluster: guides/cluster.md
      - The store: guides/store.md
      - Tasks and protocols: guides/tasks.md
      - The objective family: guides/objectives.md
      - Planners: guides/planners.md
  - Results:
      - results/index.md
      - The laptop demo: results/laptop.md
      - All four tasks on a laptop: results/laptop-4task.md
      - A search on the laptop: results/laptop-search.md
      - Laptop studies (earlier code): results/laptop-studies.md
      - Choosing the laptop presets: results/presets.md
      - "Report: laptop factorial": report-laptop-factorial/report.md
      - "Report: laptop sharing": report-laptop-sharing/report.md
      - "Report: laptop planner matrix": report-planner-matrix-laptop/report.md
      - "Report: the example (smoke)": results-report-example/report.md
      - How the laptop factorial report was made: report-laptop-factorial/README.md
      - How the example report was made: results-report-example/README.md
  - Benchmarks: benchmarks.md
  - Fidelity to the paper: fidelity.md
  - Reference:
      - CLI: reference/cli.md
      - Matrix keys: reference/matrix.md
      - Records schema: reference/records.md
      - Python API:
          - reference/api/index.md
          - results: reference/api/results.md
          - results.reliable: reference/api/results-reliable.md
          - intact.numerics: reference/api/intact-numerics.md
          - orchestrator.matrix.spec: reference/api/orchestrator-matrix-spec.md
          - orchestrator.executors: reference/api/orchestrator-executors.md
          - intact.jobs: reference/api/intact-jobs.md
          - intact.kinds: reference/api/intact-kinds.md
          - intact.planners: reference/api/intact-planners.md
          - intact.tasks: reference/api/intact-tasks.md
          - intact.objectives: reference/api/intact-objectives.md
          - intact.data.hdf5: reference/api/intact-data-hdf5.md
