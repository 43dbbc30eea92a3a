# @package _global_
# Reproduces figs 6-7 (section 3.4.1): head stability is reached rapidly; the head stops near its initial position after a short oscillation.
defaults:
  - override /motivation: head_stability

name: head_stability
steps: 1000
actuation:
  # while a neural Πmotiv warms up, a random grid move then the move undoing it, so the head is
  # at its start when the network's ranking takes over (no effect on the prototype). Elman,
  # seeds 5000 and 6000 x 8 agents, 1,500 steps: 9/16 heads stop within 15 deg of the start
  # (0/16 with random warm-up moves; prototype 10/16). Not the default elsewhere: in
  # light_stability it costs tracking (docs/comparison/online_training.md)
  warmup_moves: mirrored
