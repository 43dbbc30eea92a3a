# Feed-forward network: no memory of past inputs (a learned counterpart of the prototype system).
_target_: selfdev_torch.predictors.MLP
_partial_: true
hidden: 32            # units per hidden layer
layers: 1             # tanh hidden layers
lr: 0.1               # SGD learning rate (used when optimizer is null)
optimizer: null       # a torch.optim partial, e.g. {_target_: torch.optim.Adam, _partial_: true, lr: 0.01}
standardise: false
replay: 0
replay_updates: 0
replay_batch: 32
warmup: 0
