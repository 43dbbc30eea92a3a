# Baseline: predicts the last target seen, whatever the input.
_target_: selfdev_torch.predictors.LastValue
_partial_: true
