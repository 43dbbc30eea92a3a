"""The local light maxima of figure 13: where the perceived brightest point settled, and how the
maxima found compare with a scene's true ones.

:func:`find_maxima` works on one agent's ``(steps,)`` world position of the brightest point;
:data:`FIND_MAXIMA` and :data:`TOLERANCE` are the settings behind the figures and the claims.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

FIND_MAXIMA: dict[str, Any] = {"still": 1.5, "min_run": 5, "radius": 5.0}  # a pixel of the camera is 1.3 deg
TOLERANCE = 5.0  # degrees between a found and a true maximum for a match


@dataclass
class Maxima:
    """Local light maxima found in one agent's trajectory by :func:`find_maxima`.

    ``positions (M, 2)`` world pan/tilt of each maximum, sorted by decreasing ``dwell (M,)``
    (settled steps spent there); ``visits (M,)`` separate stays; ``labels (steps,)`` the maximum
    each step settled on (-1: not settled); ``sequence`` the visited maxima in time order, as
    ``(label, first_step, last_step)`` with consecutive stays on the same maximum joined.
    """

    positions: np.ndarray
    dwell: np.ndarray
    visits: np.ndarray
    labels: np.ndarray
    sequence: list[tuple[int, int, int]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def switches(self) -> int:
        """Moves from one maximum to another (changes in ``sequence``)."""
        return max(0, len(self.sequence) - 1)


def settled_runs(pan: np.ndarray, tilt: np.ndarray, still: float, min_run: int) -> list[tuple[int, int]]:
    """``(start, end)`` (end exclusive) of the runs of >= ``min_run`` steps over which the point
    ``(pan, tilt)`` moves by at most ``still`` (max norm) from each step to the next."""
    pan, tilt = np.asarray(pan, dtype=np.float64), np.asarray(tilt, dtype=np.float64)
    step = np.maximum(np.abs(np.diff(pan)), np.abs(np.diff(tilt)))
    calm = np.concatenate([[False], step <= still, [False]])  # calm[t]: the move t-1 -> t is still
    edges = np.flatnonzero(np.diff(calm.astype(np.int8)))  # rising at e, falling at f: calm[e+1..f]
    runs = []
    for rise, fall in zip(edges[::2], edges[1::2], strict=True):
        start, end = rise, fall + 1  # moves rise -> ... -> fall are still: steps rise..fall
        if end - start >= min_run:
            runs.append((int(start), int(end)))
    return runs


def _cluster(centres: np.ndarray, weights: np.ndarray, radius: float) -> np.ndarray:
    """Labels of a leader clustering of ``centres (R, 2)``: heaviest first, each joining the nearest
    cluster whose weighted centre lies within ``radius``, else starting one; then clusters whose
    centres are closer than ``radius`` are merged, closest pair first."""
    labels = np.full(len(centres), -1)
    sums: list[np.ndarray] = []
    mass: list[float] = []
    for i in np.argsort(-weights, kind="stable"):
        means = np.array([s / m for s, m in zip(sums, mass, strict=True)]).reshape(-1, 2)
        distance = np.hypot(*(means - centres[i]).T) if len(means) else np.zeros(0)
        if distance.size and distance.min() <= radius:
            j = int(distance.argmin())
            sums[j], mass[j] = sums[j] + weights[i] * centres[i], mass[j] + weights[i]
        else:
            j = len(sums)
            sums.append(weights[i] * centres[i])
            mass.append(weights[i])
        labels[i] = j
    return _merge(labels, np.array(sums).reshape(-1, 2), np.array(mass), radius)


def _merge(labels: np.ndarray, sums: np.ndarray, mass: np.ndarray, radius: float) -> np.ndarray:
    while len(mass) > 1:
        means = sums / mass[:, None]
        distance = np.hypot(*(means[:, None] - means[None]).transpose(2, 0, 1))
        np.fill_diagonal(distance, np.inf)
        i, j = np.unravel_index(distance.argmin(), distance.shape)
        if distance[i, j] >= radius:
            break
        i, j = min(i, j), max(i, j)
        sums[i], mass[i] = sums[i] + sums[j], mass[i] + mass[j]
        sums, mass = np.delete(sums, j, 0), np.delete(mass, j)
        labels = np.where(labels == j, i, np.where(labels > j, labels - 1, labels))
    return labels


def find_maxima(
    pan: np.ndarray,
    tilt: np.ndarray,
    *,
    still: float = 1.5,
    min_run: int = 5,
    radius: float = 5.0,
    min_dwell: int = 0,
) -> Maxima:
    """The local light maxima one agent identified: where its perceived brightest point settled.

    Method, on one agent's ``(steps,)`` world position of the brightest point perceived
    (``light_pan``, ``light_tilt`` of a scene's trajectory):

    1. **Settled runs.** A step is still when the point moved by at most ``still`` (degrees, max
       of pan and tilt) since the previous step. Runs of at least ``min_run`` consecutive steps
       over which the point stays still are *settled*: the head dwells in view of one brightest
       point. Stillness is judged on the world position, not the relative one (``i_d``), so a
       head that oscillates around a maximum while keeping it the brightest point in view still
       counts as settled on it, and a point sliding along the image border as the head sweeps
       (relative position still, world position moving) does not.
    2. **Clustering.** Each run is summarised by its median position, weighted by its length.
       Runs are clustered greedily, longest first: a run joins the nearest cluster whose
       (dwell-weighted) centre lies within ``radius``, else it starts a new one. Clusters whose
       centres are closer than ``radius`` are then merged, closest pair first.
    3. **Dwell.** A cluster's dwell is the number of settled steps it holds; clusters with less
       than ``min_dwell`` are dropped. Maxima come sorted by decreasing dwell.

    Returns a :class:`Maxima` with positions, dwell, visits, per-step labels and the visit
    sequence (consecutive stays on one maximum joined; unsettled steps in between ignored).
    """
    pan, tilt = np.asarray(pan, dtype=np.float64), np.asarray(tilt, dtype=np.float64)
    runs = settled_runs(pan, tilt, still, min_run)
    labels = np.full(pan.shape, -1)
    if not runs:
        return Maxima(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, int), labels, [])
    centres = np.array([[np.median(pan[a:b]), np.median(tilt[a:b])] for a, b in runs])
    lengths = np.array([b - a for a, b in runs], dtype=np.float64)
    run_labels = _cluster(centres, lengths, radius)
    dwell = np.bincount(run_labels, weights=lengths).astype(int)
    keep = np.flatnonzero(dwell >= max(min_dwell, 1))
    order = keep[np.argsort(-dwell[keep], kind="stable")]
    rename = {int(old): new for new, old in enumerate(order)}
    positions = np.zeros((len(order), 2))
    for new, old in enumerate(order):
        members = run_labels == old
        positions[new] = (centres[members] * lengths[members, None]).sum(0) / lengths[members].sum()
    sequence: list[tuple[int, int, int]] = []
    for (a, b), old in zip(runs, run_labels, strict=True):
        if int(old) not in rename:
            continue
        label = rename[int(old)]
        labels[a:b] = label
        if sequence and sequence[-1][0] == label:
            sequence[-1] = (label, sequence[-1][1], b - 1)
        else:
            sequence.append((label, a, b - 1))
    visits = np.bincount([s[0] for s in sequence], minlength=len(order)).astype(int)
    return Maxima(positions, dwell[order], visits, labels, sequence)


@dataclass
class Match:
    """How found maxima compare with a scene's true ones (:func:`match_maxima`).

    ``found_index (K,)``: the found maximum matched to each true one (-1: none within the
    tolerance); ``error (K,)``: its distance to the true one (NaN if unmatched); ``spurious``: the
    found maxima matched to no true one.
    """

    found_index: np.ndarray
    error: np.ndarray
    spurious: list[int]
    tolerance: float

    @property
    def matched(self) -> int:
        return int((self.found_index >= 0).sum())

    def as_dict(self) -> dict[str, Any]:
        return {
            "true": len(self.found_index),
            "matched": self.matched,
            "found_index": self.found_index,
            "error": self.error,
            "mean_error": float(np.nanmean(self.error)) if self.matched else float("nan"),
            "spurious": len(self.spurious),
            "tolerance": self.tolerance,
        }


def match_maxima(found: np.ndarray, true: np.ndarray, tolerance: float = 5.0) -> Match:
    """Matches found maxima ``(M, 2)`` to true maxima ``(K, 2)`` one to one, closest pairs first.

    A pair is allowed when its Euclidean distance (degrees of pan/tilt) is at most ``tolerance``;
    pairs are taken in increasing distance, each maximum used once.
    """
    found = np.asarray(found, dtype=np.float64).reshape(-1, 2)
    true = np.asarray(true, dtype=np.float64).reshape(-1, 2)
    index = np.full(len(true), -1)
    error = np.full(len(true), np.nan)
    if len(found) and len(true):
        distance = np.hypot(*(true[:, None] - found[None]).transpose(2, 0, 1))  # (K, M)
        used: set[int] = set()
        for flat in np.argsort(distance, axis=None, kind="stable"):
            k, m = np.unravel_index(flat, distance.shape)
            if distance[k, m] > tolerance:
                break
            if index[k] < 0 and int(m) not in used:
                index[k], error[k] = m, distance[k, m]
                used.add(int(m))
    spurious = sorted(set(range(len(found))) - {int(i) for i in index if i >= 0})
    return Match(index, error, spurious, tolerance)


def switched_pair(maxima: Maxima) -> tuple[tuple[int, int] | None, list[int]]:
    """The two maxima the head switches between most often, and the steps of those switches.

    A switch is a visit on one of the two right after a visit on the other (``maxima.sequence``),
    dated by the step the new visit begins. Ties go to the pair that switches first. ``(None,
    [])`` without any switch.
    """
    counts: dict[tuple[int, int], list[int]] = {}
    for (a, _, _), (b, first, _) in zip(maxima.sequence, maxima.sequence[1:], strict=False):
        counts.setdefault((min(a, b), max(a, b)), []).append(first)
    if not counts:
        return None, []
    pair = max(counts, key=lambda k: (len(counts[k]), -counts[k][0]))
    return pair, counts[pair]


def detail_window(maxima: Maxima, steps: int, length: int | None = None) -> tuple[int, int]:
    """The stretch of fig 12: where the head moves back and forth between two maxima.

    Rule: take the pair of maxima the head switches between most often (:func:`switched_pair`).
    Of the ``length``-step windows (default ``max(100, steps // 8)``) that begin a tenth of a
    window before one of that pair's switches, take the one holding the most of them; ties go to
    the earliest. Without any switch, the window centred on the longest visit. The window is
    clipped to the run. Returns ``(start, end)``, end exclusive.
    """
    length = min(steps, length or max(100, steps // 8))
    _, switches = switched_pair(maxima)
    starts = np.array(switches, dtype=int)
    if starts.size:
        begins = starts - length // 10
        counts = np.array([((starts >= b) & (starts < b + length)).sum() for b in begins])
        begin = int(begins[int(counts.argmax())])
    elif maxima.sequence:
        _, first, last = max(maxima.sequence, key=lambda s: s[2] - s[1])
        begin = (first + last) // 2 - length // 2
    else:
        begin = 0
    begin = int(np.clip(begin, 0, steps - length))
    return begin, begin + length
