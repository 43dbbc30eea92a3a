# An ensemble of independently initialised predictors: mean prediction; the members'
# disagreement (std of their predictions) is logged and can drive predictability.
defaults:
  - /predictor@member: elman
  - _self_
_target_: selfdev_torch.predictors.Ensemble
_partial_: true
members: 5
