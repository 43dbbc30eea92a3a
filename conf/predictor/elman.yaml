# The paper's Elman network (section 2.4): 12 hidden/context units, tanh, one update per step.
_target_: selfdev_torch.predictors.Elman
_partial_: true
hidden: 12
lr: 0.1               # SGD learning rate (used when optimizer is null)
optimizer: null       # or e.g. {_target_: torch.optim.Adam, _partial_: true, lr: 0.01}
