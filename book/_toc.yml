# Table of contents (sphinx-external-toc format, read by Jupyter Book 1).
format: jb-book
root: 01_preface
parts:
- chapters:
  - file: 02_blackbox
  - file: 03_negative_advantages
  - file: 04_ppo
  - file: 05_cma_es
  - file: 06_ppo_cma
  - file: 07_control
  - file: 08_humanoid
  - file: 09_sliders
  - file: 10_sensitivity
- caption: Reference
  chapters:
  - file: reference/command_line
  - file: reference/runs
  - file: reference/sweeps
  - file: reference/results
  - file: reference/maintenance
  - file: reference/api_algorithm
  - file: reference/api_infrastructure
  - file: reference/api_viz
