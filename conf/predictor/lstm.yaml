# Long short-term memory (torch.nn.LSTM's equations), trained online like the Elman network.
_target_: selfdev_torch.predictors.LSTM
_partial_: true
hidden: 12            # hidden units (as many as the paper's Elman network)
bptt: 1               # truncated-BPTT window k, in steps
# Online training (selfdev_torch/predictors/neural.py; README "Neural predictors" gives the
# measurements behind each value). Without these keys the network trains as the paper's: one
# SGD step per pair, on raw values (standardise: false, replay: 0, warmup: 0, optimizer: null).
lr: 0.01              # learning rate of the optimizer below (of SGD when optimizer is null)
optimizer:            # Adam: per-weight step sizes follow the drifting stream; null: SGD at lr
  _target_: torch.optim.Adam
  _partial_: true
  lr: ${..lr}
standardise: true     # inputs and targets by their running mean and std, per agent and feature
replay: 500           # pairs kept (with their recurrent state) for replay; 0: none
replay_updates: 8     # extra optimizer steps per learned pair, each on replay_batch kept pairs
replay_batch: 64      # pairs per extra step, drawn from the agent's own random stream
warmup: 300           # pairs learned before predictions are used: until then all candidates tie
