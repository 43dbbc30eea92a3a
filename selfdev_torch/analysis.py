"""Analysis of run trajectories: running averages, the paper's claims as numbers, local light maxima.

Pure numpy on the arrays of ``trajectory.npz`` (DESIGN.md §6): every function takes ``(A, steps)``
arrays (one row per agent) or ``(steps,)`` arrays of one agent, and returns numbers or arrays.
``scripts/plot_figures.py`` draws the paper's figures 2–13 from these and writes their numbers to
``docs/figures/measurements.json``; ``tests/test_reproduction.py`` asserts the verdicts.

Three parts:

- **Time series helpers**: :func:`running_mean` (the "average" curves of the paper's figures),
  :func:`correlation`, :func:`rolling_correlation`, :func:`sustained_from`, :func:`bin_coverage`.
- **Claims** (:class:`Claim`, :func:`claims`): each sentence of sections 3.2–3.4 and 4 that a
  figure supports, with the numbers that test it, the criterion (stated as text) and its verdict.
- **Local light maxima** (:func:`find_maxima`, :func:`match_maxima`, :func:`detail_window`): the
  "map" of figure 13, i.e. the world positions where the perceived brightest point settled, and
  how well they match a scene's true maxima.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

AVERAGE_WINDOW = 50  # steps of the running averages drawn as "average" curves (figs 2-11)


# ---------------------------------------------------------------------------------------------
# time series helpers


def running_mean(x: np.ndarray, window: int = AVERAGE_WINDOW) -> np.ndarray:
    """Trailing mean over the last ``window`` steps along the last axis, same shape as ``x``.

    Entry ``t`` is the mean of ``x[..., max(0, t - window + 1) : t + 1]``: the first
    ``window - 1`` entries average the steps available so far.
    """
    x = np.asarray(x, dtype=np.float64)
    steps = x.shape[-1]
    cumulative = np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(x, axis=-1)], axis=-1)
    t = np.arange(steps)
    low = np.maximum(t - window + 1, 0)
    return (cumulative[..., t + 1] - cumulative[..., low]) / (t - low + 1)


def correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation along the last axis (``(A, steps)`` → ``(A,)``); 0 where one is constant."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a - a.mean(-1, keepdims=True)
    b = b - b.mean(-1, keepdims=True)
    norm = np.sqrt((a * a).sum(-1) * (b * b).sum(-1))
    return np.divide((a * b).sum(-1), norm, out=np.zeros_like(norm), where=norm > 0)


def rolling_correlation(a: np.ndarray, b: np.ndarray, window: int) -> np.ndarray:
    """Correlation of ``a`` and ``b`` over the trailing ``window`` steps; NaN before ``window - 1``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.full(a.shape, np.nan)
    if a.shape[-1] < window:
        return out
    windows_a = np.lib.stride_tricks.sliding_window_view(a, window, axis=-1)
    windows_b = np.lib.stride_tricks.sliding_window_view(b, window, axis=-1)
    out[..., window - 1 :] = correlation(windows_a, windows_b)
    return out


def sustained_from(mask: np.ndarray) -> np.ndarray:
    """Per row, the first step from which ``mask`` holds up to the end; -1 if it fails at the last step.

    ``mask`` is ``(A, steps)`` (or ``(steps,)``) boolean; the result ``(A,)`` (or a scalar array).
    """
    mask = np.asarray(mask, dtype=bool)
    steps = mask.shape[-1]
    failing = ~mask
    last_fail = steps - 1 - np.argmax(failing[..., ::-1], axis=-1)
    first = np.where(failing.any(-1), last_fail + 1, 0)
    return np.where(first >= steps, -1, first)


def first_true(mask: np.ndarray) -> np.ndarray:
    """Per row, the first step where ``mask`` holds; -1 where it never does."""
    mask = np.asarray(mask, dtype=bool)
    return np.where(mask.any(-1), mask.argmax(-1), -1)


def bin_coverage(x: np.ndarray, low: float, high: float, width: float = 5.0) -> np.ndarray:
    """Fraction of the ``width``-wide bins of ``[low, high]`` that each row of ``x`` visits."""
    edges = np.linspace(low, high, round((high - low) / width) + 1)
    rows = np.atleast_2d(x)
    visited = [(np.histogram(np.clip(row, low, high), edges)[0] > 0).mean() for row in rows]
    return np.asarray(visited) if np.ndim(x) > 1 else np.asarray(visited[0])


def _median(values: np.ndarray) -> float:
    """Median of the valid (>= 0) entries of a per-agent step index; -1 if there is none."""
    values = np.asarray(values)
    valid = values[values >= 0]
    return float(np.median(valid)) if valid.size else -1.0


# ---------------------------------------------------------------------------------------------
# claims


@dataclass
class Claim:
    """One claim of the paper tested on a run.

    ``key`` names it (``fig03_explores_both_sides``); ``figure`` and ``section`` place it;
    ``paper`` quotes or closely paraphrases it; ``criterion`` states, in words, the test on
    ``numbers`` that decides ``holds``; ``note`` adds what the numbers show beyond the verdict.
    """

    key: str
    figure: str
    section: str
    paper: str
    criterion: str
    numbers: dict[str, Any]
    holds: bool
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "figure": self.figure,
            "section": self.section,
            "paper": self.paper,
            "criterion": self.criterion,
            "numbers": jsonable(self.numbers),
            "holds": bool(self.holds),
            "note": self.note,
        }


def jsonable(value: Any) -> Any:
    """JSON-friendly numbers: 4 significant decimals, numpy scalars and arrays as Python types."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        array = np.asarray(value)
        return [jsonable(v) for v in array] if array.ndim else jsonable(array.item())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return None if not np.isfinite(value) else float(f"{float(value):.4g}")
    return value


@dataclass
class Scene:
    """What the claims need to know of the environment: head limits, initial head, true maxima."""

    pan_limits: tuple[float, float] = (-90.0, 90.0)
    tilt_limits: tuple[float, float] = (-45.0, 45.0)
    initial_head: tuple[float, float] = (0.0, 0.0)
    maxima: np.ndarray | None = None  # (K, 2) true light maxima of a scene, world pan/tilt
    light_period: int = 126  # steps of one period of a moving light (2 pi / delta)

    @property
    def pan_range(self) -> float:
        return float(self.pan_limits[1] - self.pan_limits[0])


def _halves(t: dict[str, np.ndarray]) -> tuple[int, slice]:
    steps = t["P"].shape[-1]
    return steps, slice(steps // 2, None)


def predictability_claims(t: dict[str, np.ndarray], scene: Scene) -> list[Claim]:
    """Section 3.2, figs 2–3: P gets high quickly with small oscillations; h_pan explores around 0."""
    steps, late = _halves(t)
    P = t["P"][:, 1:]  # P(0) = 0 by convention: nothing was predicted yet
    reach = first_true(running_mean(P) >= 0.95) + 1
    early_error = t["error_s"][:, 20 : max(21, min(50, steps))].mean()
    p_late, p_std = float(t["P"][:, late].mean()), float(t["P"][:, late].std(-1).mean())
    reach_median = _median(reach)
    quick: dict[str, Any] = {
        "P_second_half": p_late,
        "steps_to_average_P_0.95_median": reach_median,
        "steps_to_average_P_0.95": reach,
        "error_s_steps_20_50": float(early_error),
        "error_s_second_half": float(t["error_s"][:, late].mean()),
    }
    h = t["h_pan"]
    crossings = (np.diff(np.sign(running_mean(h)), axis=-1) != 0).sum(-1)
    coverage = (h.max(-1) - h.min(-1)) / scene.pan_range
    right = float((h > 0).mean())
    explore = {
        "pan_range_covered_per_agent": coverage,
        "pan_range_covered_mean": float(coverage.mean()),
        "fraction_of_time_pan_above_0": right,
        "fraction_of_time_pan_above_0_per_agent": (h > 0).mean(-1),
        "zero_crossings_of_average_h_pan": crossings,
        "zero_crossings_median": float(np.median(crossings)),
        "h_pan_std_second_half": float(h[:, late].std(-1).mean()),
    }
    return [
        Claim(
            "fig02_P_high_quickly",
            "fig02",
            "3.2",
            "The average predictability P(t) quickly reaches a high value.",
            "P over the second half >= 0.95 and the 50-step average of P reaches 0.95 within the "
            "first 10% of the run (median over agents)",
            quick,
            p_late >= 0.95 and 0 <= reach_median <= 0.1 * steps,
        ),
        Claim(
            "fig02_small_oscillations",
            "fig02",
            "3.2",
            "Small oscillations can be seen near the maximum value: new trajectories explored.",
            "P over the second half has a per-agent standard deviation in [0.005, 0.05] while its "
            "mean stays >= 0.95",
            {"P_second_half": p_late, "P_std_second_half": p_std, "P_min_second_half": t["P"][:, late].min()},
            p_late >= 0.95 and 0.005 <= p_std <= 0.05,
        ),
        Claim(
            "fig03_explores_around_zero",
            "fig03",
            "3.2",
            "The average h_pan shows that the system progressively explores the amplitude of the "
            "possible pan positions by oscillating around the zero position.",
            "each agent's h_pan spans >= 50% of the pan range on average, the population spends "
            "20-80% of its time at pan > 0, and the 50-step average of h_pan crosses 0 at least "
            "twice (median over agents)",
            explore,
            coverage.mean() >= 0.5 and 0.2 < right < 0.8 and np.median(crossings) >= 2,
        ),
    ]


def familiarity_claims(t: dict[str, np.ndarray], scene: Scene) -> list[Claim]:
    """Section 3.3, figs 4–5: F rises with oscillations; the head switches side and covers the range."""
    steps, late = _halves(t)
    quarter = max(1, steps // 4)
    F = t["F"]
    first, last = float(F[:, 1 : quarter + 1].mean()), float(F[:, -quarter:].mean())
    cv = float((F[:, late].std(-1) / np.maximum(F[:, late].mean(-1), 1e-12)).mean())
    h = t["h_pan"]
    mean_first, mean_second = h[:, : steps // 2].mean(-1), h[:, late].mean(-1)
    switched = (np.sign(mean_first) != np.sign(mean_second)) & (np.abs(mean_second) > 5.0)
    high_then_low = (mean_first > 5.0) & (mean_second < -5.0)
    coverage = bin_coverage(h, *scene.pan_limits)
    low, high = scene.pan_limits
    at_limit = (np.abs(h[:, -1] - low) < 2.0) | (np.abs(h[:, -1] - high) < 2.0)
    return [
        Claim(
            "fig04_F_rises",
            "fig04",
            "3.3",
            "The robot manages progressively to reach a very high level of familiarity.",
            "mean F over the last quarter >= 1.5x its mean over the first quarter",
            {
                "F_first_quarter": first,
                "F_last_quarter": last,
                "ratio": last / max(first, 1e-12),
                "F_max_per_agent": F.max(-1),
            },
            last >= 1.5 * first,
            "F is a frequency among the last 100 transitions; the level reached is about 0.1, "
            "peaks about 0.35: higher than at the start, not 'very high' in absolute terms.",
        ),
        Claim(
            "fig04_oscillations",
            "fig04",
            "3.3",
            "We see oscillations due to the pressure of experiencing increases in familiarity.",
            "coefficient of variation of F over the second half >= 0.2 (mean over agents)",
            {"F_coefficient_of_variation_second_half": cv},
            cv >= 0.2,
        ),
        Claim(
            "fig05_high_then_low",
            "fig05",
            "3.3",
            "The robot first explored mostly high pan values then switched progressively to low "
            "pan values (the paper notes this switch is less clear than for predictability).",
            "at least half of the agents have their mean h_pan change sign between the halves",
            {
                "mean_h_pan_first_half": mean_first,
                "mean_h_pan_second_half": mean_second,
                "agents_switching_side": int(switched.sum()),
                "agents_high_then_low": int(high_then_low.sum()),
                "agents": int(h.shape[0]),
            },
            switched.mean() >= 0.5,
        ),
        Claim(
            "fig05_covers_pan_range",
            "fig05",
            "3.3",
            "At the end of the experiment, the system has covered the entire set of possible pan positions.",
            "each agent visits >= 90% of the 5-degree bins of the pan range (mean over agents)",
            {
                "bins_visited_per_agent": coverage,
                "bins_visited_mean": float(coverage.mean()),
                "bins_visited_by_population": float(bin_coverage(h.reshape(1, -1), low, high)[0]),
                "agents_ending_at_a_head_limit": int(at_limit.sum()),
                "agents": int(h.shape[0]),
            },
            coverage.mean() >= 0.9,
        ),
    ]


def _moving(h: np.ndarray, threshold: float = 0.01) -> np.ndarray:
    """``(A, steps)``: the head moved by more than ``threshold`` since the previous step."""
    moved = np.abs(np.diff(h, axis=-1, prepend=h[..., :1])) > threshold
    return moved


def head_stability_claims(t: dict[str, np.ndarray], scene: Scene) -> list[Claim]:
    """Section 3.4.1, figs 6–7: head stability is reached rapidly; the head stops near its start."""
    steps, late = _halves(t)
    settle = {}
    for axis in ("pan", "tilt"):
        quiet = running_mean(_moving(t[f"h_{axis}"]).astype(float)) <= 0.1
        settle[axis] = sustained_from(quiet)
    moving = _moving(t["h_pan"]) | _moving(t["h_tilt"])
    bounds = sorted({b for b in (0, 25, 100, 200, 500) if b < steps} | {steps})
    fractions = {f"{a}-{b}": float(moving[:, a:b].mean()) for a, b in zip(bounds, bounds[1:], strict=False)}
    distance = np.abs(t["h_pan"][:, -1] - scene.initial_head[0])
    tail = slice(-max(1, steps // 5), None)
    still_at_end = float(t["h_pan"][:, tail].std(-1).max())
    early = float(moving[:, : min(100, steps)].mean())
    rapid = max(_median(settle["pan"]), _median(settle["tilt"]))
    return [
        Claim(
            "fig06_head_stability_rapid",
            "fig06",
            "3.4.1",
            "Stability is reached rapidly for both the pan and tilt direction.",
            "for both axes, the head moves on <= 10% of the steps of every 50-step window from a "
            "step within the first 25% of the run on (median over agents), and the mean "
            "sigma_hpan, sigma_htilt over the second half are >= 0.999",
            {
                "settled_from_step_pan": settle["pan"],
                "settled_from_step_tilt": settle["tilt"],
                "settled_from_step_median_pan": _median(settle["pan"]),
                "settled_from_step_median_tilt": _median(settle["tilt"]),
                "sigma_hpan_second_half": float(t["sigma_hpan"][:, late].mean()),
                "sigma_htilt_second_half": float(t["sigma_htilt"][:, late].mean()),
                "fraction_of_steps_moving": fractions,
            },
            0 <= rapid <= 0.25 * steps
            and t["sigma_hpan"][:, late].mean() >= 0.999
            and t["sigma_htilt"][:, late].mean() >= 0.999,
        ),
        Claim(
            "fig07_stops_near_start",
            "fig07",
            "3.4.1",
            "The head position stabilizes around its initial position after a short period of oscillation.",
            "the head moved on >= 30% of the first 100 steps, is still over the last 20% (std of "
            "h_pan < 0.5 deg), and ends within 1/8 of the pan range of its start on average",
            {
                "fraction_moving_first_100_steps": early,
                "h_pan_std_last_20pct_max": still_at_end,
                "final_distance_from_start_pan": distance,
                "final_distance_mean": float(distance.mean()),
                "final_distance_max": float(distance.max()),
                "pan_range": scene.pan_range,
            },
            early >= 0.3 and still_at_end < 0.5 and distance.mean() <= scene.pan_range / 8,
        ),
    ]


def _stability_progress(sigma: np.ndarray, steps: int, fraction: float) -> np.ndarray:
    """First step at which the 50-step average of σ has gone ``fraction`` of the way from its
    value at step 50 to its median over the second half (per agent; -1 if never)."""
    average = running_mean(sigma[:, 1:])
    start = min(AVERAGE_WINDOW, average.shape[-1]) - 1
    final = np.median(sigma[:, steps // 2 :], axis=-1, keepdims=True)
    initial = average[:, start : start + 1]
    progress = (average - initial) / np.maximum(final - initial, 1e-9)
    progress[:, :start] = 0.0
    return np.where((progress >= fraction).any(-1), (progress >= fraction).argmax(-1) + 1, -1)


def light_stability_claims(t: dict[str, np.ndarray], scene: Scene) -> list[Claim]:
    """Section 3.4.2, figs 8–9: tilt stabilises before pan; after tuning the head tracks the light."""
    steps, late = _halves(t)
    progress = {
        f"{axis}_{int(f * 100)}pct": _stability_progress(t[f"sigma_id{axis}"], steps, f)
        for axis in ("pan", "tilt")
        for f in (0.5, 0.9)
    }
    medians = {key: _median(value) for key, value in progress.items()}
    tilt_first = 0 <= medians["tilt_90pct"] < medians["pan_90pct"]
    window = min(scene.light_period // 2, steps)
    rolling = rolling_correlation(t["h_pan"], t["light_pan"], window)
    tuned = first_true(rolling >= 0.9)
    tracked: dict[str, Any] = {}
    for axis in ("pan", "tilt"):
        head, light, rel = (t[key][:, late] for key in (f"h_{axis}", f"light_{axis}", f"i_d{axis}"))
        tracked[f"corr_h_light_{axis}"] = correlation(head, light)
        tracked[f"std_i_d{axis}_over_std_light_{axis}"] = rel.std(-1) / np.maximum(light.std(-1), 1e-9)
        tracked[f"mean_abs_i_d{axis}"] = float(np.abs(rel).mean())
    tracked["first_step_rolling_corr_pan_0.9"] = tuned
    tracked["first_step_rolling_corr_pan_0.9_median"] = _median(tuned)
    tracked["rolling_corr_window"] = window
    precise = (
        np.median(tracked["corr_h_light_pan"]) > 0.95
        and np.median(tracked["corr_h_light_tilt"]) > 0.95
        and np.median(tracked["std_i_dpan_over_std_light_pan"]) < 0.3
        and 0 <= _median(tuned) <= 0.2 * steps
    )
    return [
        Claim(
            "fig08_tilt_before_pan",
            "fig08",
            "3.4.2",
            "The robot manages to control the stability of the light in the tilt domain faster "
            "than in the pan domain (L < K).",
            "the 50-step average of sigma_idtilt gets 90% of the way from its value at step 50 to "
            "its second-half median earlier than sigma_idpan does (medians over agents)",
            {
                "median_steps": medians,
                **{f"steps_{key}": value for key, value in progress.items()},
                "sigma_idpan_second_half": float(t["sigma_idpan"][:, late].mean()),
                "sigma_idtilt_second_half": float(t["sigma_idtilt"][:, late].mean()),
            },
            tilt_first,
            "Measured relative to each variable's own range: sigma is computed on positions "
            "normalised by the sensory ranges, and the tilt range is half the pan range, so in "
            "absolute terms sigma_idtilt stays below sigma_idpan throughout.",
        ),
        Claim(
            "fig09_tracks_light",
            "fig09",
            "3.4.2",
            "After a short time for tuning, the robot develops a tracking behavior and follows the "
            "light quite precisely.",
            "over the second half, corr(h, light) > 0.95 on both axes and std(i_dpan) < 0.3 "
            "std(light_pan); the rolling correlation of h_pan and light_pan over half a light "
            "period first reaches 0.9 within the first 20% of the run (medians over agents)",
            tracked,
            bool(precise),
            "Tracking keeps the light at a steady offset from the image centre, not at the centre: "
            "light stability rewards a still i_d, not a zero one (see mean_abs_i_d*).",
        ),
    ]


# ---------------------------------------------------------------------------------------------
# local light maxima (figure 13)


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


def scene_claims(t: dict[str, np.ndarray], scene: Scene, tolerance: float = 5.0, **find: Any) -> list[Claim]:
    """Section 4, figs 10–13: the robot weighting (all α = k, head stability 0) in a light scene.

    ``find`` goes to :func:`find_maxima` (one call per agent, on ``light_pan``, ``light_tilt``);
    ``tolerance`` to :func:`match_maxima`.
    """
    found = [find_maxima(t["light_pan"][a], t["light_tilt"][a], **find) for a in range(t["P"].shape[0])]
    return motivation_claims(t) + maxima_claims(t, scene, found, tolerance)


def _quarters(x: np.ndarray) -> list[float]:
    """Means of ``x (A, steps)`` over each quarter of the run (step 0 left out)."""
    return [float(q.mean()) for q in np.array_split(x[:, 1:], 4, axis=-1)]


def motivation_claims(t: dict[str, np.ndarray]) -> list[Claim]:
    """Fig 10: the weighted variables get high, light stability plateaus, P and F keep rising."""
    names = ("P", "F", "sigma_idpan", "sigma_idtilt", "sigma_hpan", "sigma_htilt")
    quarters = {name: _quarters(t[name]) for name in names}
    late = {name: q[3] for name, q in quarters.items()}
    still_rising = {name: quarters[name][3] - quarters[name][2] for name in ("P", "F")}
    # share of the first-to-last-quarter rise already covered by the second quarter
    early = {n: (q[1] - q[0]) / (q[3] - q[0]) if q[3] != q[0] else 1.0 for n, q in quarters.items()}
    plateau = all(early[n] >= 0.75 for n in ("sigma_idpan", "sigma_idtilt"))
    rising = all(early[n] < 0.75 and still_rising[n] > 0 for n in ("P", "F"))
    lower = max(late["sigma_hpan"], late["sigma_htilt"]) < min(late["sigma_idpan"], late["sigma_idtilt"])
    return [
        Claim(
            "fig10_weighted_variables_high",
            "fig10",
            "4",
            "As expected the four variables associated with the weight k obtained high values.",
            "over the last quarter P, sigma_idpan and sigma_idtilt average >= 0.95 and F is higher "
            "than over the first quarter (mean over agents)",
            {"quarter_means": quarters},
            min(late["P"], late["sigma_idpan"], late["sigma_idtilt"]) >= 0.95
            and quarters["F"][3] > quarters["F"][0],
            "F is a frequency of the current transition among the last 100: its level depends on how "
            "repetitive the motion is; it swings between ~0 and 1 (fig 10).",
        ),
        Claim(
            "fig10_plateau_while_P_F_rise",
            "fig10",
            "4",
            "The relative position of light reached rapidly a plateau, but predictability and "
            "familiarity kept increasing.",
            "sigma_idpan and sigma_idtilt have covered >= 75% of their rise (first to last quarter "
            "mean) by the second quarter, while P and F have covered < 75% of theirs and still "
            "increase from the third to the last quarter (means over agents)",
            {
                "rise_covered_by_second_quarter": early,
                "change_third_to_last_quarter": still_rising,
                "quarter_means": quarters,
            },
            plateau and rising,
        ),
        Claim(
            "fig10_head_stability_lower",
            "fig10",
            "4",
            "The motivational variables for head stability oscillate at a lower level.",
            "over the last quarter, sigma_hpan and sigma_htilt average below sigma_idpan and sigma_idtilt",
            {"last_quarter_means": late},
            bool(lower),
            "sigma is computed on positions normalised by the sensory ranges: the head's range (the "
            "pan and tilt limits, 179 x 125 degrees) is about three times the camera's field of view "
            "(57.6 x 47.8) that bounds i, so the same motion costs sigma_h three times less.",
        ),
    ]


def _oscillation(head: np.ndarray, maxima: Maxima, min_visit: int = 20) -> tuple[list[float], list[bool]]:
    """Per visit of >= ``min_visit`` steps: the std of h_pan and whether it crosses the maximum's pan."""
    spread, crosses = [], []
    for label, first, last in maxima.sequence:
        if last - first + 1 < min_visit:
            continue
        offset = head[first : last + 1] - maxima.positions[label, 0]
        spread.append(float(offset.std()))
        crosses.append(bool((np.diff(np.sign(offset)) != 0).any()))
    return spread, crosses


def maxima_claims(
    t: dict[str, np.ndarray], scene: Scene, found: list[Maxima], tolerance: float
) -> list[Claim]:
    """Figs 11–13: the head settles on a local maximum, moves on to others, maps them."""
    late = slice(t["P"].shape[-1] // 2, None)
    counts = np.array([len(m) for m in found])
    switches = np.array([m.switches for m in found])
    oscillation = [_oscillation(t["h_pan"][a], m) for a, m in enumerate(found)]
    spread = [s for agent, _ in oscillation for s in agent]
    crossing = [c for _, agent in oscillation for c in agent]
    pair_switches = np.array([len(switched_pair(m)[1]) for m in found])
    claims = [
        Claim(
            "fig11_settles_and_moves_on",
            "fig11",
            "4",
            "The robot seems to track the light, but motivated for exploration, its position "
            "oscillates around a local light maximum permitting the robot to find another one.",
            "every agent settles on more than one local maximum (find_maxima) and moves from one "
            "to another at least once",
            {
                "maxima_found_per_agent": counts,
                "switches_between_maxima_per_agent": switches,
                "fraction_of_steps_settled_per_agent": [float((m.labels >= 0).mean()) for m in found],
                "median_abs_i_dpan_second_half": float(np.median(np.abs(t["i_dpan"][:, late]))),
                "h_pan_std_during_visits_median": float(np.median(spread)) if spread else float("nan"),
                "visits_where_h_pan_crosses_the_maximum": float(np.mean(crossing))
                if crossing
                else float("nan"),
            },
            bool((counts > 1).all() and (switches >= 1).all()),
            "Visits: stays of >= 20 steps on one maximum. The head keeps the maximum in view but "
            "off the image centre (light stability rewards a still i, not a centred one), so it "
            "oscillates near the maximum more often than across it.",
        ),
        Claim(
            "fig12_back_and_forth",
            "fig12",
            "4",
            "The robot switches back and forth several times between the two maxima.",
            "at least half of the agents switch >= 3 times between the two maxima they switch "
            "between most often (A-B-A-B)",
            {"switches_between_most_switched_pair_per_agent": pair_switches},
            bool((pair_switches >= 3).mean() >= 0.5),
        ),
    ]
    if scene.maxima is not None and len(scene.maxima):
        claims += _map_claims(t, scene, found, tolerance)
    return claims


def _map_claims(t: dict[str, np.ndarray], scene: Scene, found: list[Maxima], tolerance: float) -> list[Claim]:
    """Fig 13: the settled positions are a map of the true maxima; exploration is concentrated."""
    true = np.asarray(scene.maxima, dtype=np.float64)
    matches = [match_maxima(m.positions, true, tolerance) for m in found]
    matched = np.array([m.matched for m in matches])
    errors = np.concatenate([m.error[m.found_index >= 0] for m in matches])
    share = np.array([m.dwell.max() / m.dwell.sum() if len(m) else 0.0 for m in found])
    jumps = [
        float(np.hypot(*(m.positions[b] - m.positions[a])))
        for m in found
        for (a, _, _), (b, _, _) in zip(m.sequence, m.sequence[1:], strict=False)
    ]
    pairwise = np.hypot(*(true[:, None] - true[None]).transpose(2, 0, 1))[np.triu_indices(len(true), 1)]
    return [
        Claim(
            "fig13_map_of_maxima",
            "fig13",
            "4",
            "It results from this exploration a kind of 'map' of the position of the local light maxima.",
            f"each agent's settled positions match more than one of the scene's true maxima within "
            f"{tolerance:g} degrees",
            {
                "true_maxima": len(true),
                "matched_per_agent": matched,
                "spurious_per_agent": [len(m.spurious) for m in matches],
                "position_error_mean": float(errors.mean()) if errors.size else float("nan"),
                "position_error_max": float(errors.max()) if errors.size else float("nan"),
                "agent0": matches[0].as_dict(),
                "true_maxima_found_by_any_agent": int(
                    (np.array([m.found_index for m in matches]) >= 0).any(0).sum()
                ),
            },
            bool((matched > 1).all()),
        ),
        Claim(
            "fig13_concentrated_search",
            "fig13",
            "4",
            "The robot seemed to have highly explored one particular area and progressively search "
            "for other maxima in its immediate neighborhood.",
            "one maximum holds >= 50% of the settled steps (median over agents) and the moves "
            "between maxima are shorter, on average, than the mean distance between true maxima",
            {
                "dwell_share_of_main_maximum_per_agent": share,
                "dwell_share_median": float(np.median(share)),
                "switch_distance_mean": float(np.mean(jumps)) if jumps else float("nan"),
                "true_maxima_distance_mean": float(pairwise.mean()) if pairwise.size else float("nan"),
                "fraction_of_time_pan_above_0": float((t["h_pan"] > 0).mean()),
            },
            bool(np.median(share) >= 0.5 and jumps and np.mean(jumps) < pairwise.mean()),
        ),
    ]


CLAIMS: dict[str, Callable[..., list[Claim]]] = {
    "predictability": predictability_claims,
    "familiarity": familiarity_claims,
    "head_stability": head_stability_claims,
    "light_stability": light_stability_claims,
    "aibo": scene_claims,
}


def claims(
    name: str, trajectory: dict[str, np.ndarray], scene: Scene | None = None, **options: Any
) -> list[Claim]:
    """The claims tested on a run of preset ``name`` (a key of :data:`CLAIMS`); ``options`` go to
    :func:`scene_claims` (``tolerance`` and :func:`find_maxima`'s arguments)."""
    function, scene = CLAIMS[name], scene or Scene()
    return function(trajectory, scene, **options) if function is scene_claims else function(trajectory, scene)
