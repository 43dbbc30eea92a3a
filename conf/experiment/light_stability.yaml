# @package _global_
# Reproduces figs 8-9 (section 3.4.2): light stability rises (tilt before pan); the head tracks the light.
defaults:
  - override /motivation: light_stability

name: light_stability
steps: 1000
actuation:
  # rewards within 0.0015 of the best count as tied (actuation.py's select; the grid's default is
  # 1e-6, conf/actuation/grid.yaml). Seeds 5000-12000 x 8 agents, 1,500 steps, agents tracking
  # (corr pan >= 0.9, tilt >= 0.8 over the second half) per population: Elman 8,7,7,8,8,8,8,8
  # (62/64; 1e-6: 7,7,8,8,7,6,8,8, 59/64), GRU 8,8,8,8,7,7,8,8 (62/64; 1e-6: 57/64 with a 5 and
  # two 6s), so both track in 7 of 8 agents in every population. The prototype tracks 32/32 either
  # way (seeds 5000-8000) and still holds figs 8-9's claims (seeds 0-7), one agent's tilt offset
  # less steady (REPRODUCTION.md). Here only: as the grid's default it costs head_stability (Elman
  # stops near the start 16/32 against 19/32) and predictability (both sides 10/16 against 14/16);
  # docs/comparison/online_training.md "Per population"
  tie_tolerance: 0.0015
