"""The paper's claims of section 4 (figs 10–13, the robot weighting in a light scene), one function each.

As in :mod:`selfdev_torch.analysis.simulation`: each function takes a trajectory of ``(A,
steps)`` arrays and the :class:`Scene` and returns its :class:`Claim`, named by the function.
The maxima claims find each agent's local light maxima with :func:`find_maxima` (settings
:data:`FIND_MAXIMA`) and match them to the scene's true ones within :data:`TOLERANCE` degrees.
"""

from __future__ import annotations

import numpy as np

from selfdev_torch.analysis.claim import Claim, Scene, Trajectory
from selfdev_torch.analysis.maxima import (
    FIND_MAXIMA,
    TOLERANCE,
    Maxima,
    find_maxima,
    match_maxima,
    switched_pair,
)

# --- fig 10: the six motivational variables

MOTIVATIONS = ("P", "F", "sigma_idpan", "sigma_idtilt", "sigma_hpan", "sigma_htilt")


def quarter_means(t: Trajectory) -> dict[str, list[float]]:
    """Per motivational variable, its means over each quarter of the run (step 0 left out)."""
    return {
        name: [float(q.mean()) for q in np.array_split(t[name][:, 1:], 4, axis=-1)] for name in MOTIVATIONS
    }


def fig10_weighted_variables_high(t: Trajectory, scene: Scene) -> Claim:
    quarters = quarter_means(t)
    late = {name: q[3] for name, q in quarters.items()}
    return Claim(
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
    )


def fig10_plateau_while_P_F_rise(t: Trajectory, scene: Scene) -> Claim:
    quarters = quarter_means(t)
    still_rising = {name: quarters[name][3] - quarters[name][2] for name in ("P", "F")}
    # share of the first-to-last-quarter rise already covered by the second quarter
    early = {n: (q[1] - q[0]) / (q[3] - q[0]) if q[3] != q[0] else 1.0 for n, q in quarters.items()}
    plateau = all(early[n] >= 0.75 for n in ("sigma_idpan", "sigma_idtilt"))
    rising = all(early[n] < 0.75 and still_rising[n] > 0 for n in ("P", "F"))
    return Claim(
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
    )


def fig10_head_stability_lower(t: Trajectory, scene: Scene) -> Claim:
    late = {name: q[3] for name, q in quarter_means(t).items()}
    lower = max(late["sigma_hpan"], late["sigma_htilt"]) < min(late["sigma_idpan"], late["sigma_idtilt"])
    return Claim(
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
    )


# --- figs 11-13: the local light maxima


def found_maxima(t: Trajectory) -> list[Maxima]:
    """Each agent's local light maxima (:func:`find_maxima` on its perceived light, :data:`FIND_MAXIMA`)."""
    return [find_maxima(t["light_pan"][a], t["light_tilt"][a], **FIND_MAXIMA) for a in range(t["P"].shape[0])]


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


def fig11_settles_and_moves_on(t: Trajectory, scene: Scene) -> Claim:
    found = found_maxima(t)
    late = slice(t["P"].shape[-1] // 2, None)
    counts = np.array([len(m) for m in found])
    switches = np.array([m.switches for m in found])
    oscillation = [_oscillation(t["h_pan"][a], m) for a, m in enumerate(found)]
    spread = [s for agent, _ in oscillation for s in agent]
    crossing = [c for _, agent in oscillation for c in agent]
    return Claim(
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
            "visits_where_h_pan_crosses_the_maximum": float(np.mean(crossing)) if crossing else float("nan"),
        },
        bool((counts > 1).all() and (switches >= 1).all()),
        "Visits: stays of >= 20 steps on one maximum. The head keeps the maximum in view but "
        "off the image centre (light stability rewards a still i, not a centred one), so it "
        "oscillates near the maximum more often than across it.",
    )


def fig12_back_and_forth(t: Trajectory, scene: Scene) -> Claim:
    pair_switches = np.array([len(switched_pair(m)[1]) for m in found_maxima(t)])
    return Claim(
        "fig12_back_and_forth",
        "fig12",
        "4",
        "The robot switches back and forth several times between the two maxima.",
        "at least half of the agents switch >= 3 times between the two maxima they switch "
        "between most often (A-B-A-B)",
        {"switches_between_most_switched_pair_per_agent": pair_switches},
        bool((pair_switches >= 3).mean() >= 0.5),
    )


def _true_maxima(scene: Scene) -> np.ndarray:
    if scene.maxima is None or not len(scene.maxima):
        raise ValueError("the fig 13 claims need a scene with true maxima (Environment.maxima)")
    return np.asarray(scene.maxima, dtype=np.float64)


def fig13_map_of_maxima(t: Trajectory, scene: Scene) -> Claim:
    true = _true_maxima(scene)
    matches = [match_maxima(m.positions, true, TOLERANCE) for m in found_maxima(t)]
    matched = np.array([m.matched for m in matches])
    errors = np.concatenate([m.error[m.found_index >= 0] for m in matches])
    return Claim(
        "fig13_map_of_maxima",
        "fig13",
        "4",
        "It results from this exploration a kind of 'map' of the position of the local light maxima.",
        f"each agent's settled positions match more than one of the scene's true maxima within "
        f"{TOLERANCE:g} degrees",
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
    )


def fig13_concentrated_search(t: Trajectory, scene: Scene) -> Claim:
    true = _true_maxima(scene)
    found = found_maxima(t)
    share = np.array([m.dwell.max() / m.dwell.sum() if len(m) else 0.0 for m in found])
    jumps = [
        float(np.hypot(*(m.positions[b] - m.positions[a])))
        for m in found
        for (a, _, _), (b, _, _) in zip(m.sequence, m.sequence[1:], strict=False)
    ]
    pairwise = np.hypot(*(true[:, None] - true[None]).transpose(2, 0, 1))[np.triu_indices(len(true), 1)]
    return Claim(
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
    )
