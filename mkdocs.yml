site_name: nmr-formation
site_description: Multi-robot formation control under safety constraints, a wheel-level simulator, PettingZoo env, the paper's expert and PPO residual agents.
docs_dir: docs
site_dir: site
# `make docs` builds it into site/ (`mkdocs build --strict`: any warning fails the build, and so
# `make test`). Every page is a committed file or a docstring, never a copy: the home page includes
# README.md, the env page renders FormationEnv's class docstring, the API pages render docstrings.
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

# _ext/ is build code, not a page; traces.npz (5.5 MB) is behind the figures and linked nowhere
exclude_docs: |
  /_ext/
  *.npz

# a page missing from the nav, a broken link or anchor is a warning, so it fails the build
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
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  # rewrites the included README's relative links (docs/...) to resolve from docs/index.md
  - include-markdown
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings' reST roles, `::` blocks, grouped `a, b:` args and python-control block
            # headers, rendered as Markdown (see the module docstring); the sources stay unedited
            extensions:
              - docs/_ext/rst_habits.py:ReSTHabits
            # types come from the annotations, never from docstrings
            docstring_options:
              warn_missing_types: false
            docstring_style: google
            merge_init_into_class: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true

nav:
  - Home: index.md
  - Environment: env.md
  - Architecture: architecture.md
  - Paper deviations: paper_deviations.md
  - Reproduction:
      - reproduction/index.md
      - reproduction/table3.md
      - reproduction/baselines.md
      - reproduction/robustness.md
      - reproduction/sweep.md
      - reproduction/case2.md
      - reproduction/trigger_analysis.md
  - Results:
      - results/README.md
      - results/report.md
      - Trigger-inflation ablation: results/ablation/README.md
      - Ablation report: results/ablation/report.md
      - MARL (TorchRL): results/marl/README.md
      - MARL table: results/marl/table.md
      - Procedural worlds of the shipped configs: world_acceptance.md
      - "PPO-Lagrangian: dual ascent vs PID": results/dual_update/README.md
      - Dual update table: results/dual_update/table.md
      - "PPO-Lagrangian across topologies": results/dual_update/topologies.md
      - Optimal-control reference: results/optimal_control/README.md
  - Benchmarks:
      - benchmarks/README.md
      - Scale: benchmarks/scale.md
      - Cold start (empty cache, prebuilt, warm): benchmarks/cold_start.md
      - Redesign vs 5826a79: benchmarks/redesign_vs_5826a79.md
      - Redesign vs 5826a79 (padded): benchmarks/redesign_vs_5826a79_padded.md
      - Channel and sensing: benchmarks/channel.md
      - Ideal channel vs 5800e7f: benchmarks/channel_ideal_vs_5800e7f.md
      - Ideal channel vs 5800e7f (as first merged): benchmarks/channel_ideal_vs_5800e7f_at_cdea908.md
      - Accuracy of nmr_env.detmath: benchmarks/ulp.md
      - Deterministic math vs fc2c7df: benchmarks/detmath_vs_fc2c7df.md
      - Cold start at fc2c7df: benchmarks/cold_start_fc2c7df.md
      - Cold start with the deterministic math: benchmarks/cold_start_detmath.md
      - Row functions vs libmvec: benchmarks/row_speed.md
      - Prebuilt kernels vs host-compiled: benchmarks/target_speed.md
  - Robustness of the expert: robustness/README.md
  - API reference:
      - nmr_env: api/nmr_env.md
      - nmr_env.env: api/nmr_env.env.md
      - nmr_env.vector_env: api/nmr_env.vector_env.md
      - nmr_env.registry: api/nmr_env.registry.md
      - nmr_env.controller: api/nmr_env.controller.md
      - nmr_env.trigger: api/nmr_env.trigger.md
      - nmr_env.layout: api/nmr_env.layout.md
      - nmr_env.stages: api/nmr_env.stages.md
      - nmr_env.observation: api/nmr_env.observation.md
      - nmr_env.reward: api/nmr_env.reward.md
      - nmr_env.cost: api/nmr_env.cost.md
      - nmr_env.channel: api/nmr_env.channel.md
      - nmr_env.sensing: api/nmr_env.sensing.md
      - nmr_env.named_scenarios: api/nmr_env.named_scenarios.md
      - nmr_env.worlds: api/nmr_env.worlds.md
      - nmr_env.state: api/nmr_env.state.md
      - nmr_env.scenario: api/nmr_env.scenario.md
      - nmr_env.dynamics: api/nmr_env.dynamics.md
      - nmr_env.formation: api/nmr_env.formation.md
      - baselines: api/baselines.md
      - baselines.paper_controller: api/baselines.paper_controller.md
      - training.train: api/training.train.md
      - training.evaluate: api/training.evaluate.md
      - training.config: api/training.config.md
      - training.worlds: api/training.worlds.md
      - training.lagrangian: api/training.lagrangian.md
      - training.runs: api/training.runs.md
      - training.sb3.run: api/training.sb3.run.md
      - training.sb3.lagrangian: api/training.sb3.lagrangian.md
      - training.evaluation.policies: api/training.evaluation.policies.md
