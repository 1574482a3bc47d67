site_name: apam_gym
site_description: Gymnasium environments for compliant truss robots built from Antagonistic Pneumatic Artificial Muscles (APAMs)
docs_dir: docs
# `mkdocs build --strict --site-dir "$(mktemp -d)"` (.ci/run); a plain `mkdocs build`
# writes site/, which .gitignore keeps out of the repository.
site_dir: site
strict: true
# every broken link, anchor or page left out of the nav fails the strict build
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

# docs/hooks.py renders a page per registered id (envs/<scene>.md) from ApamEnv's
# docstring and the id's scene, and the changelog from the repository's CHANGELOG.md.
hooks:
  - docs/hooks.py

# the hook is code, not a page
exclude_docs: |
  hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # The docstrings are Markdown-ish prose with tables and `##` sections (the env's
            # follow Gymnasium's layout), not Google or NumPy sections: render them as text.
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2

nav:
  - Home: index.md
  - Environments:
      - envs/index.md
      - apam_gym/Single-v0: envs/single.md
      - apam_gym/Triangle-v0: envs/triangle.md
      - apam_gym/Tripod-v0: envs/tripod.md
      - apam_gym/Tower-v0: envs/tower.md
      - apam_gym/Bender-v0: envs/bender.md
      - The vector env: vector-env.md
      - Domain randomisation: randomization.md
      - stable-baselines3 and rl-zoo: sb3.md
      - "Scaling: all cores, Ray RLlib": scaling.md
  - Baselines and their comparison: controllers.md
  - The APAM model: model.md
  - The paper, reproduced: paper.md
  - Feasibility of the default task: feasibility.md
  - The simulator:
      - How it integrates: numerics.md
      - Architecture: architecture.md
  - Benchmarks:
      - Accuracy: benchmarks/accuracy.md
      - Convergence: benchmarks/convergence.md
      - Throughput: benchmarks/throughput.md
  - API reference:
      - reference/index.md
      - Environments: reference/envs.md
      - Integrations: reference/integrations.md
      - Model: reference/model.md
      - Task: reference/task.md
      - Simulation: reference/sim.md
      - Scenes, evaluation, rendering, warm-up: reference/misc.md
      - Reports: reference/reports.md
  - Changelog: changelog.md
