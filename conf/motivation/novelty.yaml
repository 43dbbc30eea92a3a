# Driven only by novelty, Pi_s's prediction error (the signal of ICM and RND; beyond the
# paper, docs/curiosity.md), maximised with r_max.
defaults:
  - all       # windows, bins and scales
  - _self_
extra: [novelty]
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt  novelty
  alpha: [0.0, 0.0, 0.0,    0.0,     0.0,   0.0,     1.0]
  functions: [inc, inc, max, max, max, max, max]
