# Gated recurrent unit (torch.nn.GRU's equations), trained online like the Elman network.
_target_: selfdev_torch.predictors.GRU
_partial_: true
hidden: 12            # hidden units (as many as the paper's Elman network)
bptt: 1               # truncated-BPTT window k, in steps
# Online training (selfdev_torch/predictors/neural.py; README "Neural predictors" gives the
# measurements behind each value, and how to switch them off for the paper's plain training:
# one SGD step per pair on raw values).
lr: 0.01              # learning rate of the default optimizer, Adam
optimizer: null       # null: Adam at lr; or a torch.optim partial, e.g. {_target_: torch.optim.SGD, _partial_: true, lr: 0.1}
standardise: true     # inputs and targets by their running mean and std, per agent and feature
replay: 500           # pairs kept (with their recurrent state) for replay; 0: none
replay_updates: 8     # extra optimizer steps per learned pair, each on replay_batch kept pairs
replay_batch: 64      # pairs per extra step, drawn from the agent's own random stream
warmup: 300           # pairs learned before predictions are used: until then all candidates tie
