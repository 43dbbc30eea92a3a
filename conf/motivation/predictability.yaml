# Driven only predictability (section 3.2, figs 2-3).
defaults:
  - all       # windows, bins and scales
  - _self_
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt
  alpha: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
