# @package _global_
# Reproduces figs 6-7 (section 3.4.1): head stability is reached rapidly; the head stops near its initial position after a short oscillation.
defaults:
  - override /motivation: head_stability

name: head_stability
steps: 1000
