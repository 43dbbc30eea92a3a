# Candidates on a regular grid over the motor range (section 2.5).
_target_: selfdev_torch.actuation.Actuation
candidates: 49        # N: a square n x n grid; 7 x 7 over [-3, 3] steps by 1 deg, the light's tilt speed (docs/architecture.md)
horizon: 1            # T of eq 15: anticipated steps
epsilon: 0.0          # probability of a random candidate instead of the best (paper: 0)
tie_tolerance: 1.0e-6 # rewards this close to the best count as tied, broken at random
reachable: false      # true: clip candidates to the move the head can still make (see actuation.py)
generator:
  _target_: selfdev_torch.actuation.GridCandidates
  _partial_: true
