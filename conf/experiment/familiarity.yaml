# @package _global_
# Reproduces figs 4-5 (section 3.3): F rises with oscillations; by the end the head has visited the whole pan range.
defaults:
  - override /motivation: familiarity

name: familiarity
steps: 1000
