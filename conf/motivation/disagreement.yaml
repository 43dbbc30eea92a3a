# Driven only by disagreement, the spread of an ensemble Pi_s's members (Pathak et al. 2019;
# beyond the paper, docs/curiosity.md), maximised with r_max. Needs an ensemble Pi_s:
#   motivation=disagreement predictor@predictors.s=ensemble
defaults:
  - all       # windows, bins and scales
  - _self_
extra: [disagreement]
reward:
  #       P    F    s_idpan s_idtilt s_hpan s_htilt  disagreement
  alpha: [0.0, 0.0, 0.0,    0.0,     0.0,   0.0,     1.0]
  functions: [inc, inc, max, max, max, max, max]
