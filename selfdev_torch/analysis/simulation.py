"""The paper's claims of sections 3.2–3.4 (figs 2–9, the simulated light), one function each.

Each function takes a trajectory of ``(A, steps)`` arrays and the :class:`Scene`, and returns its
:class:`Claim`; the function's name is the claim's key. :mod:`selfdev_torch.experiments` lists
which claims belong to which experiment and the verdict REPRODUCTION.md reports for each.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from selfdev_torch.analysis.claim import Claim, Scene, Trajectory, halves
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

# --- section 3.2, figs 2-3: predictability


def fig02_P_high_quickly(t: Trajectory, scene: Scene) -> Claim:
    steps, late = halves(t)
    P = t["P"][:, 1:]  # P(0) = 0 by convention: nothing was predicted yet
    reach = first_true(running_mean(P) >= 0.95) + 1
    early_error = t["error_s"][:, 20 : max(21, min(50, steps))].mean()
    p_late = float(t["P"][:, late].mean())
    reach_median = valid_median(reach)
    numbers: dict[str, Any] = {
        "P_second_half": p_late,
        "steps_to_average_P_0.95_median": reach_median,
        "steps_to_average_P_0.95": reach,
        "error_s_steps_20_50": float(early_error),
        "error_s_second_half": float(t["error_s"][:, late].mean()),
    }
    return Claim(
        "fig02_P_high_quickly",
        "fig02",
        "3.2",
        "The average predictability P(t) quickly reaches a high value.",
        "P over the second half >= 0.95 and the 50-step average of P reaches 0.95 within the "
        "first 10% of the run (median over agents)",
        numbers,
        p_late >= 0.95 and 0 <= reach_median <= 0.1 * steps,
    )


def fig02_small_oscillations(t: Trajectory, scene: Scene) -> Claim:
    _, late = halves(t)
    p_late, p_std = float(t["P"][:, late].mean()), float(t["P"][:, late].std(-1).mean())
    return Claim(
        "fig02_small_oscillations",
        "fig02",
        "3.2",
        "Small oscillations can be seen near the maximum value: new trajectories explored.",
        "P over the second half has a per-agent standard deviation in [0.005, 0.05] while its "
        "mean stays >= 0.95",
        {"P_second_half": p_late, "P_std_second_half": p_std, "P_min_second_half": t["P"][:, late].min()},
        p_late >= 0.95 and 0.005 <= p_std <= 0.05,
    )


def fig03_explores_around_zero(t: Trajectory, scene: Scene) -> Claim:
    _, late = halves(t)
    h = t["h_pan"]
    crossings = (np.diff(np.sign(running_mean(h)), axis=-1) != 0).sum(-1)
    coverage = (h.max(-1) - h.min(-1)) / scene.pan_range
    right = float((h > 0).mean())
    numbers = {
        "pan_range_covered_per_agent": coverage,
        "pan_range_covered_mean": float(coverage.mean()),
        "fraction_of_time_pan_above_0": right,
        "fraction_of_time_pan_above_0_per_agent": (h > 0).mean(-1),
        "zero_crossings_of_average_h_pan": crossings,
        "zero_crossings_median": float(np.median(crossings)),
        "h_pan_std_second_half": float(h[:, late].std(-1).mean()),
    }
    return Claim(
        "fig03_explores_around_zero",
        "fig03",
        "3.2",
        "The average h_pan shows that the system progressively explores the amplitude of the "
        "possible pan positions by oscillating around the zero position.",
        "each agent's h_pan spans >= 50% of the pan range on average, the population spends "
        "20-80% of its time at pan > 0, and the 50-step average of h_pan crosses 0 at least "
        "twice (median over agents)",
        numbers,
        bool(coverage.mean() >= 0.5 and 0.2 < right < 0.8 and np.median(crossings) >= 2),
    )


# --- section 3.3, figs 4-5: familiarity


def _quarter_means(F: np.ndarray) -> tuple[float, float]:
    """Mean of ``F`` over the first quarter (from step 1) and over the last quarter."""
    quarter = max(1, F.shape[-1] // 4)
    return float(F[:, 1 : quarter + 1].mean()), float(F[:, -quarter:].mean())


def fig04_F_rises(t: Trajectory, scene: Scene) -> Claim:
    first, last = _quarter_means(t["F"])
    return Claim(
        "fig04_F_rises",
        "fig04",
        "3.3",
        "The robot manages progressively to reach a very high level of familiarity.",
        "mean F over the last quarter >= 1.5x its mean over the first quarter",
        {
            "F_first_quarter": first,
            "F_last_quarter": last,
            "ratio": last / max(first, 1e-12),
            "F_max_per_agent": t["F"].max(-1),
        },
        last >= 1.5 * first,
        "F is a frequency among the last 100 transitions; the level reached is about 0.1, "
        "peaks about 0.35: higher than at the start, not 'very high' in absolute terms.",
    )


def fig04_oscillations(t: Trajectory, scene: Scene) -> Claim:
    _, late = halves(t)
    F = t["F"][:, late]
    cv = float((F.std(-1) / np.maximum(F.mean(-1), 1e-12)).mean())
    return Claim(
        "fig04_oscillations",
        "fig04",
        "3.3",
        "We see oscillations due to the pressure of experiencing increases in familiarity.",
        "coefficient of variation of F over the second half >= 0.2 (mean over agents)",
        {"F_coefficient_of_variation_second_half": cv},
        cv >= 0.2,
    )


def fig05_high_then_low(t: Trajectory, scene: Scene) -> Claim:
    steps, late = halves(t)
    h = t["h_pan"]
    mean_first, mean_second = h[:, : steps // 2].mean(-1), h[:, late].mean(-1)
    switched = (np.sign(mean_first) != np.sign(mean_second)) & (np.abs(mean_second) > 5.0)
    high_then_low = (mean_first > 5.0) & (mean_second < -5.0)
    return Claim(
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
        bool(switched.mean() >= 0.5),
    )


def fig05_covers_pan_range(t: Trajectory, scene: Scene) -> Claim:
    h = t["h_pan"]
    low, high = scene.pan_limits
    coverage = bin_coverage(h, low, high)
    at_limit = (np.abs(h[:, -1] - low) < 2.0) | (np.abs(h[:, -1] - high) < 2.0)
    return Claim(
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
        bool(coverage.mean() >= 0.9),
    )


# --- section 3.4.1, figs 6-7: head stability


def _moving(h: np.ndarray, threshold: float = 0.01) -> np.ndarray:
    """``(A, steps)``: the head moved by more than ``threshold`` since the previous step."""
    return np.abs(np.diff(h, axis=-1, prepend=h[..., :1])) > threshold


def fig06_head_stability_rapid(t: Trajectory, scene: Scene) -> Claim:
    steps, late = halves(t)
    settle = {}
    for axis in ("pan", "tilt"):
        quiet = running_mean(_moving(t[f"h_{axis}"]).astype(float)) <= 0.1
        settle[axis] = sustained_from(quiet)
    moving = _moving(t["h_pan"]) | _moving(t["h_tilt"])
    bounds = sorted({b for b in (0, 25, 100, 200, 500) if b < steps} | {steps})
    fractions = {f"{a}-{b}": float(moving[:, a:b].mean()) for a, b in zip(bounds, bounds[1:], strict=False)}
    rapid = max(valid_median(settle["pan"]), valid_median(settle["tilt"]))
    return Claim(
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
            "settled_from_step_median_pan": valid_median(settle["pan"]),
            "settled_from_step_median_tilt": valid_median(settle["tilt"]),
            "sigma_hpan_second_half": float(t["sigma_hpan"][:, late].mean()),
            "sigma_htilt_second_half": float(t["sigma_htilt"][:, late].mean()),
            "fraction_of_steps_moving": fractions,
        },
        bool(
            0 <= rapid <= 0.25 * steps
            and t["sigma_hpan"][:, late].mean() >= 0.999
            and t["sigma_htilt"][:, late].mean() >= 0.999
        ),
    )


def fig07_stops_near_start(t: Trajectory, scene: Scene) -> Claim:
    steps = t["P"].shape[-1]
    moving = _moving(t["h_pan"]) | _moving(t["h_tilt"])
    distance = np.abs(t["h_pan"][:, -1] - scene.initial_head[0])
    tail = slice(-max(1, steps // 5), None)
    still_at_end = float(t["h_pan"][:, tail].std(-1).max())
    early = float(moving[:, : min(100, steps)].mean())
    return Claim(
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
        bool(early >= 0.3 and still_at_end < 0.5 and distance.mean() <= scene.pan_range / 8),
    )


# --- section 3.4.2, figs 8-9: light stability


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


def fig08_tilt_before_pan(t: Trajectory, scene: Scene) -> Claim:
    steps, late = halves(t)
    progress = {
        f"{axis}_{int(f * 100)}pct": _stability_progress(t[f"sigma_id{axis}"], steps, f)
        for axis in ("pan", "tilt")
        for f in (0.5, 0.9)
    }
    medians = {key: valid_median(value) for key, value in progress.items()}
    return Claim(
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
        0 <= medians["tilt_90pct"] < medians["pan_90pct"],
        "Measured relative to each variable's own range: sigma is computed on positions "
        "normalised by the sensory ranges, and the tilt range is half the pan range, so in "
        "absolute terms sigma_idtilt stays below sigma_idpan throughout.",
    )


def fig09_tracks_light(t: Trajectory, scene: Scene) -> Claim:
    steps, late = halves(t)
    window = min(scene.light_period // 2, steps)
    tuned = first_true(rolling_correlation(t["h_pan"], t["light_pan"], window) >= 0.9)
    tracked: dict[str, Any] = {}
    for axis in ("pan", "tilt"):
        head, light, rel = (t[key][:, late] for key in (f"h_{axis}", f"light_{axis}", f"i_d{axis}"))
        tracked[f"corr_h_light_{axis}"] = correlation(head, light)
        tracked[f"std_i_d{axis}_over_std_light_{axis}"] = rel.std(-1) / np.maximum(light.std(-1), 1e-9)
        tracked[f"mean_abs_i_d{axis}"] = float(np.abs(rel).mean())
    tracked["first_step_rolling_corr_pan_0.9"] = tuned
    tracked["first_step_rolling_corr_pan_0.9_median"] = valid_median(tuned)
    tracked["rolling_corr_window"] = window
    precise = (
        np.median(tracked["corr_h_light_pan"]) > 0.95
        and np.median(tracked["corr_h_light_tilt"]) > 0.95
        and np.median(tracked["std_i_dpan_over_std_light_pan"]) < 0.3
        and 0 <= valid_median(tuned) <= 0.2 * steps
    )
    return Claim(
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
    )
