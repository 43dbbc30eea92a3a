"""Robustness of the paper's behaviours over many seeds and long runs.

Each preset runs as one population (agent ``i`` is seed ``seed + i``) for longer than the
figures' 1000 steps, and each behaviour is judged per agent. A verdict is the share of agents
for which it holds, with a Wilson 95% interval, against the target share. The per-agent figures
behind the verdicts (time at a head limit, light lost and regained, where the head stops, pan
coverage over time) go into the report too, so that a failing agent can be looked at.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from selfdev_torch.analysis import Scene, correlation, find_maxima, jsonable, rolling_correlation
from selfdev_torch.config import compose_config
from selfdev_torch.outputs import Recorder
from selfdev_torch.run import Simulation, build
from selfdev_torch.stats import wilson_interval

LIMIT_TOLERANCE = 1.0  # degrees: the head is "at a limit" within this of a pan or tilt limit
COVERAGE_STEPS = (1000, 3000, 5000)


# the presets the report runs, and their steps: long enough for the head to get stuck, or not
PRESETS = {
    "light_stability": 3000,
    "head_stability": 3000,
    "predictability": 3000,
    "familiarity": 5000,
    "aibo": 3000,
}


def run_population(
    name: str, steps: int, agents: int, seed: int, overrides: tuple[str, ...] = ()
) -> tuple[dict[str, np.ndarray], Scene]:
    """Runs preset ``name`` as one population of ``agents`` (seeds ``seed``…); trajectory and scene."""
    cfg = compose_config(
        [f"experiment={name}", f"agents={agents}", f"steps={steps}", f"seed={seed}", *overrides]
    )
    agent, env, device = build(cfg)
    recorder = Recorder(agents, steps, device, cfg.log.flush_every)
    Simulation(agent, env).run(steps, recorder, progress=False)
    recorder.flush()
    return recorder.trajectory(), Scene.of(env)


def at_limit(t: dict[str, np.ndarray], scene: Scene, tolerance: float = LIMIT_TOLERANCE) -> np.ndarray:
    """``(A, steps)`` bool: the head within ``tolerance`` degrees of a pan or tilt limit."""
    (pan_low, pan_high), (tilt_low, tilt_high) = scene.pan_limits, scene.tilt_limits
    pan, tilt = t["h_pan"], t["h_tilt"]
    return (
        (pan <= pan_low + tolerance)
        | (pan >= pan_high - tolerance)
        | (tilt <= tilt_low + tolerance)
        | (tilt >= tilt_high - tolerance)
    )


def tracking_events(
    t: dict[str, np.ndarray], window: int, hold: float = 0.9, lose: float = 0.5
) -> list[dict[str, list[int]]]:
    """Per agent, the steps where it lost and regained the light in pan.

    The head *holds* the light while the correlation of ``h_pan`` and ``light_pan`` over the
    trailing ``window`` steps (one light period) is at least ``hold``; it *loses* it when that
    falls below ``lose`` after having held it, and *regains* it when it holds it again.
    """
    rolling = rolling_correlation(t["h_pan"], t["light_pan"], window)
    events = []
    for row in rolling:
        lost: list[int] = []
        regained: list[int] = []
        holding = False
        for step, value in enumerate(row):
            if np.isnan(value):
                continue
            if not holding and value >= hold:
                if lost:
                    regained.append(step)
                holding = True
            elif holding and value < lose:
                lost.append(step)
                holding = False
        events.append({"lost": lost, "regained": regained})
    return events


def coverage(t: dict[str, np.ndarray], scene: Scene, steps: int) -> np.ndarray:
    """``(A,)`` share of the pan range between the lowest and highest pan reached by ``steps``."""
    pan = t["h_pan"][:, :steps]
    return (pan.max(1) - pan.min(1)) / scene.pan_range


@dataclass
class Check:
    """One per-agent criterion: which agents pass, and the target share of agents."""

    key: str
    criterion: str
    passed: np.ndarray  # (A,) bool
    target: float  # the share of agents that must pass

    def as_dict(self) -> dict[str, Any]:
        n, k = len(self.passed), int(self.passed.sum())
        low, high = wilson_interval(k, n)
        return {
            "criterion": self.criterion,
            "agents": n,
            "passed": k,
            "share": k / n,
            "interval95": [low, high],
            "target": self.target,
            "holds": k / n >= self.target,
            "failing_agents": np.flatnonzero(~self.passed).tolist(),
        }


@dataclass
class Result:
    """The report's figures for one preset's population."""

    name: str
    steps: int
    agents: int
    checks: list[Check]
    per_agent: dict[str, Any] = field(default_factory=dict)
    population: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "steps": self.steps,
            "agents": self.agents,
            "checks": {c.key: c.as_dict() for c in self.checks},
            "per_agent": _jsonable(self.per_agent),
            "population": _jsonable(self.population),
        }


def evaluate(name: str, t: dict[str, np.ndarray], scene: Scene) -> Result:
    """The robustness checks of preset ``name`` on its trajectory ``t`` (arrays ``(A, steps)``)."""
    agents, steps = t["h_pan"].shape
    half = steps // 2
    limit = at_limit(t, scene)
    per_agent: dict[str, Any] = {
        "limit_share_run": limit.mean(1),
        "limit_share_second_half": limit[:, half:].mean(1),
    }
    result = Result(name, steps, agents, [], per_agent)
    EVALUATORS[name](t, scene, result)
    return result


def _light_stability(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    half = result.steps // 2
    pan = correlation(t["h_pan"][:, half:], t["light_pan"][:, half:])
    tilt = correlation(t["h_tilt"][:, half:], t["light_tilt"][:, half:])
    events = tracking_events(t, scene.light_period)
    for_good = np.array(
        [bool(e["lost"]) and (not e["regained"] or e["regained"][-1] < e["lost"][-1]) for e in events]
    )
    result.per_agent.update(
        corr_pan_second_half=pan,
        corr_tilt_second_half=tilt,
        offset_pan_second_half=t["i_dpan"][:, half:].mean(1),
        offset_tilt_second_half=t["i_dtilt"][:, half:].mean(1),
        light_lost_at=[e["lost"] for e in events],
        light_regained_at=[e["regained"] for e in events],
    )
    result.checks += [
        Check(
            "tracks",
            "corr(h_pan, light_pan) >= 0.9 and corr(h_tilt, light_tilt) >= 0.8 over the second half",
            (pan >= 0.9) & (tilt >= 0.8),
            1.0,
        ),
        Check(
            "never_lost_for_good",
            "the light, once held (one-period correlation >= 0.9), is not lost "
            "(< 0.5) without being held again before the end",
            ~for_good,
            1.0,
        ),
    ]


def _head_stability(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    start = np.array(scene.initial_head, dtype=np.float64)
    end = np.stack([t["h_pan"][:, -1], t["h_tilt"][:, -1]], -1)
    distance = np.hypot(*(end - start).T)
    last = slice(-min(200, t["h_pan"].shape[1]), None)
    spread = np.maximum(np.ptp(t["h_pan"][:, last], axis=1), np.ptp(t["h_tilt"][:, last], axis=1))
    still = spread <= 2.0
    moving = (np.abs(t["m_dpan"]) > 0.01) | (np.abs(t["m_dtilt"]) > 0.01)
    last_move = np.where(moving.any(1), t["h_pan"].shape[1] - 1 - moving[:, ::-1].argmax(1), 0)
    result.per_agent.update(stop_distance=distance, last_move_step=last_move)
    result.checks += [
        Check(
            "stops_near_start",
            "the head has stopped (pan and tilt each within a 2° span over the "
            "last 200 steps) within 15° of its initial position",
            still & (distance <= 15.0),
            0.9,
        ),
    ]


def _sides(t: dict[str, np.ndarray]) -> np.ndarray:
    return (t["h_pan"] > 0).mean(1)


def _exploring(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    for steps in COVERAGE_STEPS:
        if steps <= result.steps:
            result.per_agent[f"pan_coverage_by_{steps}"] = coverage(t, scene, steps)


def _predictability(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    _exploring(t, scene, result)
    right = _sides(t)
    result.per_agent["share_at_pan_above_0"] = right
    limit = result.per_agent["limit_share_second_half"]
    result.checks += [
        Check(
            "both_sides", "between 10% and 90% of the run at pan > 0", (right >= 0.1) & (right <= 0.9), 0.9
        ),
        Check("not_at_limit", "at most 20% of the second half at a head limit", limit <= 0.2, 1.0),
    ]


def _familiarity(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    _exploring(t, scene, result)
    result.per_agent["share_at_pan_above_0"] = _sides(t)
    final = coverage(t, scene, result.steps)
    limit = result.per_agent["limit_share_second_half"]
    result.checks += [
        Check(
            "covers_pan_range", f"covers >= 90% of the pan range by step {result.steps}", final >= 0.9, 0.9
        ),
        Check("not_at_limit", "at most 20% of the second half at a head limit", limit <= 0.2, 1.0),
    ]


def _aibo(t: dict[str, np.ndarray], scene: Scene, result: Result) -> None:
    found = [find_maxima(t["light_pan"][a], t["light_tilt"][a]) for a in range(result.agents)]
    held = np.array([int((m.dwell >= 20).sum()) for m in found])
    switches = np.array([m.switches for m in found])
    quarter = result.steps // 4
    rises = {key: _rise(t[key][:, 1:quarter].mean(1), t[key][:, -quarter:].mean(1)) for key in ("P", "F")}
    limit = result.per_agent["limit_share_run"]
    result.per_agent.update(patches_held=held, switches=switches)
    result.population.update({f"{key}_rise": value for key, value in rises.items()})
    rise = all(r["rises"] for r in rises.values())
    result.checks += [
        Check("not_at_limit", "at most 20% of the run pressed on a head limit", limit <= 0.2, 1.0),
        Check(
            "holds_and_moves",
            "holds >= 2 light maxima (>= 20 settled steps each) and moves between them",
            (held >= 2) & (switches >= 1),
            1.0,
        ),
        Check(
            "p_and_f_rise",
            "P and F rise from the first quarter to the last: the mean over agents "
            "of the rise exceeds twice its standard error (one verdict for the population)",
            np.full(result.agents, rise),
            1.0,
        ),
    ]


def _rise(first: np.ndarray, last: np.ndarray) -> dict[str, Any]:
    """The first- and last-quarter means over agents, and whether the paired rise is more than
    twice its standard error (a rise of 0.001 in P is no rise)."""
    change = last - first
    error = change.std(ddof=1) / math.sqrt(len(change)) if len(change) > 1 else 0.0
    return {
        "first": float(first.mean()),
        "last": float(last.mean()),
        "rises": bool(change.mean() > 2 * error and change.mean() > 0),
    }


EVALUATORS = {
    "light_stability": _light_stability,
    "head_stability": _head_stability,
    "predictability": _predictability,
    "familiarity": _familiarity,
    "aibo": _aibo,
}


def _jsonable(value: Any) -> Any:
    """:func:`analysis.jsonable`, also for lists of unequal lengths (the per-agent event lists)."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return jsonable(value)


# ---------------------------------------------------------------------------------------------
# the report


def summary_rows(result: dict[str, Any]) -> list[str]:
    """Markdown table rows (check, criterion, passed, share [95%], target, verdict) of one preset."""
    rows = []
    for key, check in result["checks"].items():
        low, high = check["interval95"]
        verdict = "holds" if check["holds"] else "**fails**"
        rows.append(
            f"| `{key}` | {check['criterion']} | {check['passed']}/{check['agents']} | "
            f"{check['share']:.0%} [{low:.0%}, {high:.0%}] | ≥ {check['target']:.0%} | {verdict} |"
        )
    return rows


def figures_line(result: dict[str, Any]) -> str:
    """One line of the per-agent figures that matter for the preset (means and extremes)."""
    per_agent = result["per_agent"]
    limit = np.asarray(per_agent["limit_share_second_half"], dtype=float)
    parts = [f"time at a head limit over the second half: mean {limit.mean():.0%}, max {limit.max():.0%}"]
    for steps in COVERAGE_STEPS:
        key = f"pan_coverage_by_{steps}"
        if key in per_agent:
            values = np.asarray(per_agent[key], dtype=float)
            parts.append(f"pan coverage by step {steps}: mean {values.mean():.0%}, min {values.min():.0%}")
    if "stop_distance" in per_agent:
        distance = np.asarray(per_agent["stop_distance"], dtype=float)
        parts.append(
            f"stop distance from the start: median {np.median(distance):.1f}°, max {distance.max():.1f}°"
        )
    if "light_lost_at" in per_agent:
        lost = [len(e) for e in per_agent["light_lost_at"]]
        regained = [len(e) for e in per_agent["light_regained_at"]]
        first = [e[0] for e in per_agent["light_lost_at"] if e]
        when = f", first losses at steps {sorted(first)[:8]}" if first else ""
        parts.append(
            f"light lost {sum(lost)} times by {sum(1 for n in lost if n)} agents, "
            f"regained {sum(regained)} times{when}"
        )
        corr = np.asarray(per_agent["corr_pan_second_half"], dtype=float)
        parts.append(
            f"corr pan min {corr.min():.3f}, tilt min {np.min(per_agent['corr_tilt_second_half']):.3f}"
        )
    if "patches_held" in per_agent:
        held = np.asarray(per_agent["patches_held"])
        parts.append(f"maxima held per agent {held.min()}–{held.max()} (mean {held.mean():.1f})")
        for key, rise in result["population"].items():
            parts.append(
                f"{key.split('_')[0]} {rise['first']:.3f} → {rise['last']:.3f} (first → last quarter)"
            )
    run_limit = np.asarray(per_agent["limit_share_run"], dtype=float)
    parts.append(f"time at a limit over the whole run: max {run_limit.max():.0%}")
    return "; ".join(parts) + "."
