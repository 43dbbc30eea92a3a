# Candidates on a regular grid over the motor range (section 2.5).
_target_: selfdev_torch.actuation.Actuation
candidates: 25        # N: a square, n x n grid (odd n contains the zero command)
horizon: 1            # T of eq 15: anticipated steps
epsilon: 0.0          # probability of a random candidate instead of the best (paper: 0)
tie_tolerance: 1.0e-6 # rewards this close to the best count as tied, broken at random
generator:
  _target_: selfdev_torch.actuation.GridCandidates
  _partial_: true
