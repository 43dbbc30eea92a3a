# Random shooting: N candidates drawn uniformly over the motor range, per agent and step.
defaults:
  - grid
  - _self_
generator:
  _target_: selfdev_torch.actuation.RandomCandidates
  _partial_: true
