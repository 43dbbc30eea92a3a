# The paper's Elman network (section 2.4): 12 hidden/context units, tanh, one update per step.
_target_: selfdev_torch.predictors.Elman
_partial_: true       # the agent fills in agents, in/out dims, random stream and device
hidden: 12            # hidden/context units (the paper's 12)
lr: 0.1               # SGD learning rate (used when optimizer is null)
bptt: 1               # truncated-BPTT window k; 1 is the paper's training (context as an input)
optimizer: null       # e.g. predictor.optimizer='{_target_: torch.optim.Adam, _partial_: true, lr: 0.01}'
standardise: false
replay: 0
replay_updates: 0
replay_batch: 32
warmup: 0
