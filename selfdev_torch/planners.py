"""The planners compared: the paper's grid of candidates against the cross-entropy method.

For each of the paper's four presets, one population per planner (``actuation=grid``, the
default, and ``actuation=cem``), agent ``i`` seeded ``seed + i``, judged three ways:

- **behaviour**: the robustness checks (:func:`selfdev_torch.robustness.evaluate`) over the
  whole run, and the paper's claims (:mod:`selfdev_torch.experiments`) per agent over the
  figures' first 1000 steps; agents passing, with Wilson 95% intervals;
- **anticipated reward reached**: every ``every`` steps, for the same state (the agent's own,
  in its own run), the best reward each planner finds through the agent's devices (eq 15)
  and the true one-step reward of the command it would choose
  (:func:`selfdev_torch.diagnostics.true_rewards`); the run itself is untouched (the scorers
  draw from a stream of their own);
- **time per step**: wall time of the closed loop's steps (probes excluded) for the population.

:func:`markdown` writes the report (``scripts/compare_planners.py``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from selfdev_torch.actuation import Actuation
from selfdev_torch.analysis import Scene, per_agent
from selfdev_torch.config import compose_config
from selfdev_torch.diagnostics import advanced_states, true_rewards
from selfdev_torch.experiments import EXPERIMENTS
from selfdev_torch.outputs import Recorder
from selfdev_torch.robustness import PRESETS as ROBUSTNESS_STEPS
from selfdev_torch.robustness import evaluate
from selfdev_torch.run import Simulation, build, instantiate
from selfdev_torch.stats import mean_ci, wilson_interval

PRESETS = ("light_stability", "head_stability", "predictability", "familiarity")
PLANNERS = {"grid": (), "cem": ("actuation=cem",)}  # each planner's overrides
FIGURE_STEPS = 1000  # the paper's claims are judged on the figures' length


def compare(preset: str, steps: int | None, agents: int, seed: int, every: int) -> dict[str, dict[str, Any]]:
    """Both planners on ``preset`` (``steps``: None for the robustness report's length)."""
    steps = steps or ROBUSTNESS_STEPS[preset]
    results = {name: run(preset, name, steps, agents, seed, every) for name in PLANNERS}
    for name, ms in timing(preset, agents, seed, min(steps, TIMING_STEPS)).items():
        results[name]["ms_per_step_interleaved"] = ms
    return results


TIMING_STEPS = 500


def timing(preset: str, agents: int, seed: int, steps: int) -> dict[str, float]:
    """Milliseconds per closed-loop step of each planner's population, their steps taken in
    turn so that both see the same load of the machine."""
    loops = {}
    for name, extra in PLANNERS.items():
        cfg = compose_config([f"experiment={preset}", f"agents={agents}", f"seed={seed}", *extra])
        loops[name] = Simulation(*build(cfg)[:2])
    seconds = dict.fromkeys(loops, 0.0)
    for _ in range(steps):
        for name, loop in loops.items():
            start = time.perf_counter()
            loop.step()
            seconds[name] += time.perf_counter() - start
    return {name: 1000.0 * total / steps for name, total in seconds.items()}


def run(preset: str, planner: str, steps: int, agents: int, seed: int, every: int) -> dict[str, Any]:
    """One population of ``preset`` driven by ``planner``; its verdicts, scores and timing."""
    overrides = [f"experiment={preset}", f"agents={agents}", f"steps={steps}", f"seed={seed}"]
    cfg = compose_config([*overrides, *PLANNERS[planner]])
    agent, env, device = build(cfg)
    scorers = {
        name: instantiate(compose_config(list(extra)).actuation, "actuation", reward=agent.motivation.reward)
        for name, extra in PLANNERS.items()
    }
    stream = agent.root_rng.child("planners")  # the scorers' draws, apart from the run's
    simulation = Simulation(agent, env)
    recorder = Recorder(agents, steps, device, cfg.log.flush_every)
    probes: dict[str, list] = {f"{kind}_{name}": [] for kind in ("anticipated", "true") for name in scorers}
    seconds = 0.0
    for t in range(steps):
        if t % every == 0:
            for name, scorer in scorers.items():
                anticipated, true = score(agent, env, scorer, stream)
                probes[f"anticipated_{name}"].append(anticipated)
                probes[f"true_{name}"].append(true)
        start = time.perf_counter()
        row = simulation.step()
        seconds += time.perf_counter() - start
        recorder.record(row)
    recorder.flush()
    trajectory, scene = recorder.trajectory(), Scene.of(env)
    scores = {k: torch.stack(v).cpu().numpy() for k, v in probes.items()}  # (K, A) each
    return {
        "steps": steps,
        "agents": agents,
        "checks": {c.key: c.as_dict() for c in evaluate(preset, trajectory, scene).checks},
        "claims": claims(preset, trajectory, scene),
        "scores": summarise(scores),
        "moves": moves(trajectory),
        "ms_per_step": 1000.0 * seconds / steps,
    }


STILL = 0.01  # degrees: a command smaller than this is no move


def moves(trajectory: dict[str, np.ndarray], last: int = 200) -> dict[str, Any]:
    """The commands over the last ``last`` steps: mean size (degrees) and share of steps with no
    move, each agent's, then means over agents with 95% t-intervals."""
    size = np.hypot(trajectory["m_dpan"], trajectory["m_dtilt"])[:, -last:]
    still = (size < STILL).mean(1)
    return {"last": size.shape[1], "size": _mean_ci(size.mean(1)), "still": _mean_ci(still, 0.0, 1.0)}


def _mean_ci(values: np.ndarray, low: float = -np.inf, high: float = np.inf) -> dict[str, Any]:
    """The mean of ``values (A,)`` and its 95% t-interval (clipped to ``[low, high]``)."""
    centre, half = mean_ci(values)
    interval = [max(low, float(centre - half)), min(high, float(centre + half))]
    return {"mean": float(centre), "interval95": interval}


def score(agent: Any, env: Any, actuation: Actuation, stream: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """For the agent's current state: the best reward ``actuation`` anticipates through the
    agent's devices ``(A,)``, and the true one-step reward of the command it chooses ``(A,)``."""
    bounds = agent.normalisation.reach(agent.s) if actuation.reachable else None
    states = advanced_states(agent, agent.predictors, agent.states)
    with torch.no_grad():
        command, anticipated = actuation.act(agent.s, agent.motiv, agent.predictors, states, stream, bounds)
    return anticipated, true_rewards(agent, env, command[:, None])[:, 0]


def claims(preset: str, trajectory: dict[str, np.ndarray], scene: Scene) -> dict[str, dict[str, Any]]:
    """Each paper claim of ``preset`` judged per agent on the first :data:`FIGURE_STEPS` steps."""
    first = {k: v[:, :FIGURE_STEPS] for k, v in trajectory.items()}
    out = {}
    for claim in EXPERIMENTS[preset].claims:
        holds = per_agent(claim.measure, first, scene)
        out[claim.key] = share(holds) | {"paper_verdict_on_grid": claim.expected}
    return out


def share(passed: np.ndarray) -> dict[str, Any]:
    """Agents passing, their share and its Wilson 95% interval."""
    n, k = len(passed), int(np.sum(passed))
    return {"passed": k, "agents": n, "share": k / n, "interval95": list(wilson_interval(k, n))}


def summarise(scores: dict[str, np.ndarray]) -> dict[str, Any]:
    """Means over agents (each agent's mean over the probed steps) with 95% t-intervals."""

    def mean(values: np.ndarray, low: float = -np.inf, high: float = np.inf) -> dict[str, Any]:
        return _mean_ci(values.mean(0), low, high)  # per agent over the probes, then over agents

    gap = scores["anticipated_cem"] - scores["anticipated_grid"]
    return {
        "probes": int(gap.shape[0]),
        "anticipated": {name: mean(scores[f"anticipated_{name}"]) for name in PLANNERS},
        "true": {name: mean(scores[f"true_{name}"]) for name in PLANNERS},
        "anticipated_cem_minus_grid": mean(gap),
        "share_cem_above_grid": mean((gap > TIE).astype(float), 0.0, 1.0),
        "share_grid_above_cem": mean((gap < -TIE).astype(float), 0.0, 1.0),
    }


TIE = 1e-6  # anticipated rewards this close count as equal (the grid's tie tolerance)


# ---------------------------------------------------------------------------------------------
# the report


def markdown(results: dict[str, dict[str, Any]], meta: dict[str, Any]) -> str:
    """docs/planners.md from the results (preset -> planner -> :func:`run`'s dict)."""
    lines = [
        "# Planners: the grid against the cross-entropy method",
        "",
        "Generated by `" + meta["command"] + "` (`selfdev_torch/planners.py`); the numbers are",
        "in `planners.json` beside this file. Do not edit by hand.",
        "",
        f"Each preset runs as one population of {meta['agents']} agents (seeds {meta['seed']}–"
        f"{meta['seed'] + meta['agents'] - 1}) per planner, with the repo's defaults otherwise:",
        "`actuation=grid` (the paper's: the 7 × 7 grid, 49 anticipations a step) and `actuation=cem`",
        f"({meta['cem']}). Intervals are 95%: Wilson's for shares of agents, Student's t over the",
        "agents for means.",
        "",
        "## Behaviour",
        "",
        "Robustness checks (`docs/robustness.md`) over the whole run, and the paper's claims",
        f"(`REPRODUCTION.md`) judged per agent on the first {FIGURE_STEPS} steps.",
        "",
        "| preset | steps | check | grid | cem |",
        "|---|---|---|---|---|",
    ]
    for preset, by in results.items():
        grid, cem = by["grid"], by["cem"]
        for kind in ("checks", "claims"):
            steps = grid["steps"] if kind == "checks" else min(grid["steps"], FIGURE_STEPS)
            for key, entry in grid[kind].items():
                label = f"`{key}`" + (f" (target ≥ {entry['target']:.0%})" if kind == "checks" else "")
                lines.append(f"| {preset} | {steps} | {label} | {_share(entry)} | {_share(cem[kind][key])} |")
    lines += [
        "",
        "## Anticipated reward reached, for the same state",
        "",
        f"Every {meta['every']} steps of each run, both planners plan from the agent's current state",
        "through its devices (eq 15, horizon 1): the best reward each anticipates, and the reward",
        "its command truly brings one step later (`diagnostics.true_rewards`). States are those of",
        "the run named (its own planner drives it). Shares: the probed steps where one planner's",
        f"best is above the other's by more than {TIE:g}.",
        "",
        "| preset | run | anticipated: grid | anticipated: cem | cem − grid | cem above | grid above |"
        " true: grid | true: cem |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, by in results.items():
        for planner, result in by.items():
            s = result["scores"]
            lines.append(
                f"| {preset} | {planner} | {_mean(s['anticipated']['grid'])} | "
                f"{_mean(s['anticipated']['cem'])} | {_mean(s['anticipated_cem_minus_grid'])} | "
                f"{_mean(s['share_cem_above_grid'], '.0%')} | {_mean(s['share_grid_above_cem'], '.0%')} | "
                f"{_mean(s['true']['grid'])} | {_mean(s['true']['cem'])} |"
            )
    lines += [
        "",
        "## Commands",
        "",
        "The commands over the last steps of each run: their mean size and the share of steps",
        f"with no move (under {STILL}° in pan and tilt together). The grid holds the exact no-move",
        "command (its centre); CEM draws from a continuous distribution, so the best command it",
        "draws is, in general, a small move rather than none.",
        "",
        "| preset | last steps | size: grid (°) | size: cem (°) | no move: grid | no move: cem |",
        "|---|---|---|---|---|---|",
    ]
    for preset, by in results.items():
        grid, cem = by["grid"]["moves"], by["cem"]["moves"]
        lines.append(
            f"| {preset} | {grid['last']} | {_mean(grid['size'], '.3f')} | {_mean(cem['size'], '.3f')} | "
            f"{_mean(grid['still'], '.0%')} | {_mean(cem['still'], '.0%')} |"
        )
    lines += [
        "",
        "## Time per step",
        "",
        f"Wall time of one closed-loop step of the whole population ({meta['agents']} agents, "
        f"{meta['device']}; {meta['machine']}, shared with other work). *Interleaved*: both",
        f"planners' populations built again and stepped in turn for the first {TIMING_STEPS} steps, so",
        "that both see the same load; *whole run*: the runs above, probes excluded.",
        "",
        "| preset | grid (ms) | cem (ms) | cem / grid | whole run: grid (ms) | cem (ms) | cem / grid |",
        "|---|---|---|---|---|---|---|",
    ]
    for preset, by in results.items():
        grid, cem = by["grid"], by["cem"]
        turn = [grid["ms_per_step_interleaved"], cem["ms_per_step_interleaved"]]
        whole = [grid["ms_per_step"], cem["ms_per_step"]]
        lines.append(
            f"| {preset} | {turn[0]:.2f} | {turn[1]:.2f} | {turn[1] / turn[0]:.2f} | "
            f"{whole[0]:.2f} | {whole[1]:.2f} | {whole[1] / whole[0]:.2f} |"
        )
    lines += ["", "## Reading", "", *reading(results), "", *meta.get("notes", [])]
    return "\n".join(lines).rstrip() + "\n"


def reading(results: dict[str, dict[str, Any]]) -> list[str]:
    """What the tables show, computed from them (so it cannot drift from the numbers)."""
    differ, total = [], 0
    for preset, by in results.items():
        for kind in ("checks", "claims"):
            for key, grid in by["grid"][kind].items():
                total += 1
                cem = by["cem"][kind][key]
                if (
                    grid["interval95"][1] < cem["interval95"][0]
                    or cem["interval95"][1] < grid["interval95"][0]
                ):
                    differ.append(f"{preset} `{key}` (grid {grid['passed']}, cem {cem['passed']})")
    same = total - len(differ)
    lines = [
        f"- Behaviour: {same} of {total} checks and claims give agent counts whose 95% intervals "
        f"overlap (no difference shown at {_agents(results)} seeds)"
        + (f"; the intervals are apart for {', '.join(differ)}." if differ else ".")
    ]
    gaps = []
    for preset, by in results.items():
        gap = by["grid"]["scores"]["anticipated_cem_minus_grid"]
        low, high = gap["interval95"]
        side = "above" if low > 0 else "below" if high < 0 else "level with"
        gaps.append(f"{preset}: CEM {side} the grid ({gap['mean']:+.4f})")
    lines.append("- Anticipated reward on the grid's own states: " + "; ".join(gaps) + ".")
    still = [
        f"{preset} {by['grid']['moves']['still']['mean']:.0%} (grid), "
        f"{by['cem']['moves']['still']['mean']:.0%} (cem)"
        for preset, by in results.items()
    ]
    lines.append("- Steps with no move at the end of the runs: " + "; ".join(still) + ".")
    key = "ms_per_step_interleaved"
    ratios = [by["cem"][key] / by["grid"][key] for by in results.values()]
    lines.append(
        f"- Time: a CEM step costs {min(ratios):.1f}–{max(ratios):.1f} times a grid step (interleaved)."
    )
    return lines


def _agents(results: dict[str, dict[str, Any]]) -> int:
    return next(iter(results.values()))["grid"]["agents"]


def _share(entry: dict[str, Any]) -> str:
    low, high = entry["interval95"]
    return f"{entry['passed']}/{entry['agents']} [{low:.0%}, {high:.0%}]"


def _mean(entry: dict[str, Any], spec: str = ".4f") -> str:
    low, high = entry["interval95"]
    return f"{entry['mean']:{spec}} [{low:{spec}}, {high:{spec}}]"
