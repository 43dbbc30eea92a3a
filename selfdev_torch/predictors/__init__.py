"""Prediction devices Πm, Πs, Πmotiv (paper section 2.4; docs/architecture.md, "Parts and contracts").

From the paper: :class:`Prototype` and :class:`Elman`. Beyond it: :class:`GRU`, :class:`LSTM`,
:class:`MLP`, :class:`RLS` (recursive least squares), :class:`Ensemble` of any of them, and the
:class:`LastValue` baseline.
"""

from selfdev_torch.predictors.base import LastValue, Predictor, mean_abs_error
from selfdev_torch.predictors.ensemble import Ensemble
from selfdev_torch.predictors.neural import MLP, NeuralPredictor
from selfdev_torch.predictors.prototype import Prototype
from selfdev_torch.predictors.recurrent import GRU, LSTM, Elman
from selfdev_torch.predictors.rls import RLS

__all__ = [
    "GRU",
    "LSTM",
    "MLP",
    "RLS",
    "Elman",
    "Ensemble",
    "LastValue",
    "NeuralPredictor",
    "Predictor",
    "Prototype",
    "mean_abs_error",
]
