# Candidates on a regular grid over the motor range (section 2.5).
_target_: selfdev_torch.actuation.Actuation
candidates: 49        # N: a square n x n grid; 7 x 7 over [-3, 3] steps by 1 deg, the light's tilt speed (docs/architecture.md)
horizon: 1            # T of eq 15: anticipated steps
epsilon: 0.0          # probability of a random candidate instead of the best (paper: 0)
tie_tolerance: 1.0e-6 # rewards this close to the best count as tied, broken at random. Wider tolerances
                      # stop the head nearer its start but keep it twitching once stopped: over 32
                      # head_stability agents x 1000 steps, 20/32 stopped within 15 deg with 1e-6,
                      # 25/32 with 0.0015 or 0.003 and 0/32 with 0.006; with 0.002 one of the 4 tested
                      # agents still moved at the end of the run (fig 7's stillness); see docs/robustness.md
                      # light_stability, seeds 5000-12000 x 8 agents, 1500 steps, 12-unit Elman: 0.0015 tracked
                      # 7 or 8 in every population (62/64), 1e-6 59/64; GRU 62/64 against
                      # 57/64 (docs/comparison/online_training.md "Per population"), so the light_stability
                      # preset sets 0.0015 (conf/experiment/light_stability.yaml); the others keep 1e-6
reachable: true       # clip each candidate to the move the head can still make, so every command that
                      # pushes into a head limit becomes the one move that stops there (see actuation.py).
                      # predictability, 32 agents x 3000 steps: 1/32 agents at most 20% of the second
                      # half at a limit without it, 30/32 with it; see docs/robustness.md
near_limits: clip     # with reachable, what the candidates look like near a limit: clip (each clipped to the
                      # reach, so every push becomes the one move that stops there, counted once), or spread
                      # (the grid squeezed linearly into the moves the head can still make: no two the same,
                      # none pushing; unchanged away from the limits). The predictability preset spreads
                      # (conf/experiment/predictability.yaml gives the measurements)
warmup_moves: random  # while a neural Πmotiv warms up (predictions tied): random (the tie-break), or
                      # mirrored (a random candidate, then the move undoing it; the head_stability
                      # preset's). No effect on the prototype. Elman, 16 agents: mirrored takes
                      # head_stability from 0/16 to 9/16 heads stopped near the start, but
                      # light_stability tracking from 10/16 to 6/16 (gru 14/16 to 7/16);
                      # docs/comparison/online_training.md
generator:
  _target_: selfdev_torch.actuation.GridCandidates
  _partial_: true
