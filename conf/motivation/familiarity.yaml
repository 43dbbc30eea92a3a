# Driven only familiarity (section 3.3, figs 4-5).
defaults:
  - all       # windows, bins and scales
  - _self_
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt
  alpha: [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
