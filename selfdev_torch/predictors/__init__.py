"""Prediction devices Πm, Πs, Πmotiv (paper section 2.4; DESIGN.md §4)."""

from selfdev_torch.predictors.base import LastValue, Predictor, mean_abs_error
from selfdev_torch.predictors.elman import Elman
from selfdev_torch.predictors.prototype import Prototype

__all__ = ["Elman", "LastValue", "Predictor", "Prototype", "mean_abs_error"]
