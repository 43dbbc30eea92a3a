"""Why the head-limits attracted: what one agent predicts and selects, step by step.

For chosen steps of a single agent's run, each candidate command's reward as the devices
anticipate it and as it would really be, which candidates tie, whether a command pushes into a
head limit, and what Πmotiv's prototype memory holds near the current state. The robustness
report (``scripts/robustness.py``) summarises them with :func:`explain`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from selfdev_torch.analysis import Scene
from selfdev_torch.config import compose_config
from selfdev_torch.diagnostics import predicted_rewards, true_rewards
from selfdev_torch.outputs import Recorder
from selfdev_torch.robustness import at_limit
from selfdev_torch.run import Simulation, build


@dataclass
class Landscape:
    """One agent's candidates at one step: commands, predicted and true anticipated rewards."""

    step: int
    head: tuple[float, float]
    commands: np.ndarray  # (N, 2) in degrees, as executed (after any clipping to the reach)
    predicted: np.ndarray  # (N,) the reward anticipated through the devices (T = 1)
    true: np.ndarray  # (N,) the reward the same command would really have brought
    chosen: int
    tied: int  # candidates within the tie tolerance of the best predicted reward
    memory_near: int  # Πmotiv prototypes within ``radius`` (normalised) of the current S
    commands_near: int  # distinct commands (to 0.1 of the range) among those prototypes
    pushes: np.ndarray  # (N,) bool: the command would take the head beyond a limit
    at_limit: bool  # the head is within LIMIT_TOLERANCE of a limit


def landscapes(
    preset: str,
    seed: int,
    steps: int,
    probe: list[int],
    overrides: tuple[str, ...] = (),
    radius: float = 0.05,
) -> tuple[dict[str, np.ndarray], list[Landscape]]:
    """Runs one agent (seed ``seed``) of ``preset`` and records :class:`Landscape` at ``probe`` steps.

    The true reward of a candidate is :func:`selfdev_torch.diagnostics.true_rewards`: copies of
    the environment and the motivation step with it, so the run itself is untouched (the grid
    generator draws no random numbers). Horizon 1 only: the anticipated reward is then one
    evaluation of eq 11.
    """
    cfg = compose_config([f"experiment={preset}", "agents=1", f"steps={steps}", f"seed={seed}", *overrides])
    agent, env, device = build(cfg)
    simulation = Simulation(agent, env)
    recorder = Recorder(1, steps, device, cfg.log.flush_every)
    found = []
    for t in range(steps):
        if t in probe:
            found.append(_landscape(agent, env, t, radius, Scene.of(env)))
        recorder.record(simulation.step())
    recorder.flush()
    return recorder.trajectory(), found


def _landscape(agent: Any, env: Any, step: int, radius: float, scene: Scene) -> Landscape:
    actuation = agent.actuation
    commands = actuation.generator.generate(1, agent.rng)
    commands, _ = actuation.within_reach(commands, agent.normalisation.reach(agent.s))
    predicted = predicted_rewards(agent, agent.predictors, agent.states, commands)[0]
    true = true_rewards(agent, env, commands)[0].cpu().numpy()
    in_units = agent.normalisation.motor_units(commands[0])
    best = predicted.max()
    memory = getattr(agent.predictors.motiv, "inputs", None)
    memory_near = commands_near = 0
    if memory is not None:
        stored = memory[0, : agent.predictors.motiv.count]
        close = (stored[:, 2:] - agent.s[0]).norm(dim=-1) < radius
        memory_near = int(close.sum())
        commands_near = len(torch.unique(torch.round(stored[close, :2] * 10), dim=0))
    norm = agent.normalisation
    head = norm.low[4:] + agent.s[0, 2:] * norm.span[4:]
    goal = head.cpu().numpy() + in_units.cpu().numpy()  # (N, 2)
    low = np.array([scene.pan_limits[0], scene.tilt_limits[0]]) - 1e-3
    high = np.array([scene.pan_limits[1], scene.tilt_limits[1]]) + 1e-3
    pan, tilt = head.cpu().numpy()
    near = bool(at_limit({"h_pan": np.array(pan), "h_tilt": np.array(tilt)}, scene))
    pushes = ((goal < low) | (goal > high)).any(-1) & near
    return Landscape(
        step,
        (float(head[0]), float(head[1])),
        in_units.cpu().numpy(),
        predicted.cpu().numpy(),
        true,
        int(predicted.argmax()),
        int((predicted >= best - actuation.tie_tolerance).sum()),
        memory_near,
        commands_near,
        pushes,
        near,
    )


def explain(found: list[Landscape]) -> dict[str, Any]:
    """What the probed steps show: at a limit, how often the chosen and the truly best commands
    push into it, how well the predicted rewards rank the candidates, how many tie."""
    at = [f for f in found if f.at_limit]
    away = [f for f in found if not f.at_limit]

    def ranks(group: list[Landscape]) -> float:
        values = [_rank_correlation(f.predicted, f.true) for f in group]
        return float(np.nanmean(values)) if values else float("nan")

    def share(group: list[Landscape], test: Any) -> float:
        return float(np.mean([test(f) for f in group])) if group else float("nan")

    return {
        "probed": len(found),
        "at_limit": len(at),
        "first_at_limit": at[0].step if at else -1,
        "chosen_pushes_at_limit": share(at, lambda f: f.pushes[f.chosen]),
        "best_pushes_at_limit": share(at, lambda f: f.pushes[int(np.argmax(f.true))]),
        "chosen_is_best": share(found, lambda f: f.chosen == int(np.argmax(f.true))),
        "all_tied": share(found, lambda f: f.tied == len(f.predicted)),
        "rank_correlation_at_limit": ranks(at),
        "rank_correlation_away": ranks(away),
        "memory_near_at_limit": share(at, lambda f: f.memory_near),
        "memory_near_away": share(away, lambda f: f.memory_near),
        "commands_near_at_limit": share(at, lambda f: f.commands_near),
        "commands_near_away": share(away, lambda f: f.commands_near),
    }


def _rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's correlation (ties ranked in order); NaN if either is constant."""
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])
