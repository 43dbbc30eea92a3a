# @package _global_
# Reproduces figs 2-3 (section 3.2): P rises quickly and stays high with small oscillations; the head explores on both sides of zero.
defaults:
  - override /motivation: predictability

name: predictability
steps: 1000
actuation:
  near_limits: spread  # the grid squeezed into the moves the head can still make near a limit, rather than
                       # clipped onto the stop (conf/actuation/grid.yaml). With T = 1 a limit is where the most
                       # predictable move is (staying), so each surprise sends the head back there
                       # (docs/architecture.md, "Choices that decide the dynamics"); spread leaves the stop
                       # one pan move in 7 there, not 1 in 4. Seeds 5000-8000 x 8 agents, agents at most 20% of the second half
                       # at a limit, clip -> spread: prototype 1500 steps 21/32 -> 26/32, 3000 steps
                       # 27/32 -> 30/32; elman 1500 steps 26/32 -> 29/32, 3000 steps 28/32 -> 30/32. The
                       # cost: prototype heads 10-90% of the run at pan > 0, 31/32 -> 28/32 at 1500 steps
                       # (elman 23/32 -> 27/32); docs/comparison/online_training.md
                       # The grid stays: random shooting (actuation=random) takes elman to 63/64 at most
                       # 20% at a limit (seeds 5000-12000) and prototype to 31/32, but both sides to
                       # 51/64 and 26/32 (grid 54/64, 28/32); docs/comparison/online_training.md
