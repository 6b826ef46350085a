# Table of contents (sphinx-external-toc format, read by Jupyter Book 1).
# Chapters are numbered (the preface, the root, is not), and so are figures and tables within them
# (numfig_secnum_depth in _config.yml): Fig. 3.2 is the second figure of the third chapter.
format: jb-book
root: 01_preface
parts:
- numbered: 2
  chapters:
  - file: 02_blackbox
  - file: 03_negative_advantages
  - file: 04_ppo
  - file: 05_cma_es
  - file: 06_ppo_cma
  - file: 07_control
  - file: 08_humanoid
  - file: 09_sliders
  - file: 10_sensitivity
  - file: 11_conclusion
  - file: 12_appendix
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
