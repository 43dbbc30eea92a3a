"""Analysis of run trajectories: the paper's claims as numbers, time series helpers, light maxima.

Pure numpy on the arrays of ``trajectory.npz`` (docs/architecture.md, "Outputs"): ``(A, steps)``
arrays, one row per agent. By job:

- :mod:`~selfdev_torch.analysis.series`: running means (the "average" curves of the figures),
  correlations, first and sustained steps, bin coverage;
- :mod:`~selfdev_torch.analysis.maxima`: the local light maxima of fig 13 (:func:`find_maxima`,
  :func:`match_maxima`, :func:`detail_window`);
- :mod:`~selfdev_torch.analysis.claim`: :class:`Claim`, :class:`Scene` (the environment's facts),
  :func:`per_agent` (a claim's verdict agent by agent);
- :mod:`~selfdev_torch.analysis.simulation` and :mod:`~selfdev_torch.analysis.scene`: one function
  per claim of the paper, sections 3.2–3.4 and 4.

Which claims belong to which experiment, and their expected verdicts, is
:mod:`selfdev_torch.experiments`.
"""

from selfdev_torch.analysis.claim import Claim, ClaimFunction, Scene, Trajectory, jsonable, per_agent
from selfdev_torch.analysis.maxima import (
    FIND_MAXIMA,
    TOLERANCE,
    Match,
    Maxima,
    detail_window,
    find_maxima,
    match_maxima,
    settled_runs,
    switched_pair,
)
from selfdev_torch.analysis.series import (
    AVERAGE_WINDOW,
    bin_coverage,
    correlation,
    first_true,
    rolling_correlation,
    running_mean,
    sustained_from,
    valid_median,
)

__all__ = [
    "AVERAGE_WINDOW",
    "FIND_MAXIMA",
    "TOLERANCE",
    "Claim",
    "ClaimFunction",
    "Match",
    "Maxima",
    "Scene",
    "Trajectory",
    "bin_coverage",
    "correlation",
    "detail_window",
    "find_maxima",
    "first_true",
    "jsonable",
    "match_maxima",
    "per_agent",
    "rolling_correlation",
    "running_mean",
    "settled_runs",
    "sustained_from",
    "switched_pair",
    "valid_median",
]
