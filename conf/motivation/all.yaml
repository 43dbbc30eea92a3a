# The paper's robot weighting (section 4): every alpha = k = 1, head stability 0.
# The windows and scales below are shared by every motivation preset.
_target_: selfdev_torch.motivation.Motivation
familiarity_window: 100     # T of eq 5: transitions remembered for F, steps
familiarity_bins: 4         # bins per normalised variable when a transition is discretised
stability_window: 2          # T of eq 6: steps averaged for <s_i>_T (short: sigma then tells commands apart; 5+ tracks loosely)
stability_scale: 1.0        # deviation (fraction of the variable's range) where sigma reaches 0
error_scale: 1.0            # Pi_s error where P reaches 0
predictability_from: error  # error (eq 4) or disagreement (spread of an ensemble Pi_s; beyond the paper)
extra: []                   # variables after the six (beyond the paper, docs/curiosity.md): any of
                            # learning_progress, novelty, disagreement; alpha and functions then hold
                            # one entry per variable (the presets motivation=learning_progress, ...)
learning_progress:          # IAC (used when extra has learning_progress; docs/curiosity.md, "Learning progress")
  regions: 16               # most regions per agent (a fixed-capacity layout)
  split_threshold: 100      # exemplars at which a region splits (C1; the 2007 paper: 250 over longer runs;
                            #   the sweep in docs/curiosity.md: 16 regions are all in use by 2000 steps)
  window: 20                # exemplars averaged in each of the two sliding windows (theta)
  delay: 20                 # exemplars between the two windows (tau)
reward:
  _target_: selfdev_torch.reward.Reward
  extra: ${..extra}         # the same variables
  #       P    F    s_idpan s_idtilt s_hpan s_htilt
  alpha: [1.0, 1.0, 1.0,    1.0,     0.0,   0.0]
  functions: [inc, inc, max, max, max, max]   # eqs 10 and 9, as in the paper
