# Gated recurrent unit (torch.nn.GRU's equations), trained online like the Elman network.
_target_: selfdev_torch.predictors.GRU
_partial_: true
hidden: 12            # hidden units (as many as the paper's Elman network)
lr: 0.1               # SGD learning rate (used when optimizer is null)
bptt: 1               # truncated-BPTT window k, in steps
optimizer: null       # a torch.optim partial, e.g. {_target_: torch.optim.Adam, _partial_: true, lr: 0.01}
standardise: false
replay: 0
replay_updates: 0
replay_batch: 32
warmup: 0
