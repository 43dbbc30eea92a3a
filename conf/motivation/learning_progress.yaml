# Driven only by learning progress (IAC, Oudeyer, Kaplan & Hafner 2007; beyond the paper,
# docs/curiosity.md): the decrease of Pi_s's mean error in the region of SM(t-1).
defaults:
  - all       # windows, bins and scales
  - _self_
extra: [learning_progress]
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt  LP
  alpha: [0.0, 0.0, 0.0,    0.0,     0.0,   0.0,     1.0]
  functions: [inc, inc, max, max, max, max, max]   # LP is itself a progress: r_max (eq 9)
