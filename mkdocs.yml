site_name: tradyn
site_description: TerrainUnicycle-v0 and the TRADYN terrain- and robot-aware dynamics model with MPC
docs_dir: docs
theme:
  name: readthedocs
  highlightjs: true
  hljs_languages:
    - yaml
nav:
  - Home: index.md
  - Installation: installation.md
  - Environment reference: env.md
  - Terrains: terrains.md
  - Agent API: agent.md
  - Training: training.md
  - Reproducing the paper: reproduce.md
  - Results: results.md
  - Research log: research-log.md
  - Performance: performance.md
  - bfloat16 without bf16 units: bf16.md
  - Benchmarks: benchmarks.md
  - Benchmark your agent: benchmark-your-agent.md
  - Sweeps: sweeps.md
# The figure script lives next to the pages; it is not part of the site.
exclude_docs: |
  *.py
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
  - attr_list
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
