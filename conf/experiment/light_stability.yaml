# @package _global_
# Reproduces figs 8-9 (section 3.4.2): light stability rises (tilt before pan); the head tracks the light.
defaults:
  - override /motivation: light_stability

name: light_stability
steps: 1000
