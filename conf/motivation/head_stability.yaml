# Driven only head stability (section 3.4.1, figs 6-7).
defaults:
  - all       # windows, bins and scales
  - _self_
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt
  alpha: [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]
