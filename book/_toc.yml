# Table of contents (sphinx-external-toc format, read by Jupyter Book 1).
format: jb-book
root: 01_preface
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
