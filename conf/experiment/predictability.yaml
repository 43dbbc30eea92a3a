# @package _global_
# Reproduces figs 2-3 (section 3.2): P rises quickly and stays high with small oscillations; the head explores on both sides of zero.
defaults:
  - override /motivation: predictability

name: predictability
steps: 1000
