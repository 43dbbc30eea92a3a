"""Prequential evaluation: a recorded run's sensorimotor stream replayed through any predictors,
predict-then-learn, scoring the online error each would have made on exactly the data the agent
saw (independently of the behaviour they would induce in closed loop).

The stream is the agent's own: ``M`` and ``S`` are normalised by the run's environment through
:class:`selfdev_torch.agent.Normalisation` and the devices are built by
:func:`selfdev_torch.agent.build_devices`, seeded as in the run (agent ``i`` with the run's seed
``+ i``, each device on its child stream ``predictor_<device>``). With ``SM(t) = [M(t), S(t)]``
from row ``t`` of the trajectory, the devices learn, for ``t = 0 … T−2``,

    Πm: SM(t) → M(t+1)    Πs: SM(t) → S(t+1)    Πmotiv: SM(t) → Motiv(t+1),

carrying each recurrent state along. The error at step ``t+1`` is what ``learn`` returns: the
error of the prediction made before the update. A predictor of the run's own config therefore
reproduces the run's recorded errors (row ``t`` of ``error_*`` scores the prediction of row
``t``; row 0 has none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from selfdev_torch.agent import Normalisation, build_devices
from selfdev_torch.predictors.base import DEVICES, Devices
from selfdev_torch.rng import AgentRNG
from selfdev_torch.runs import Run, load_run
from selfdev_torch.stats import area, mean_ci, tail_rows
from selfdev_torch.types import MOTIVATION, MOTOR, SENSORY, ConfigError

NEEDED = (*MOTOR, *SENSORY, *MOTIVATION)  # the trajectory arrays a replay reads


def load(folder: Path) -> Run:
    """The run in ``folder`` (:func:`selfdev_torch.load_run`); a :class:`ConfigError` if it
    cannot be replayed (no config, arrays missing, fewer than 2 steps)."""
    if not (folder / ".hydra" / "config.yaml").is_file():
        raise ConfigError(str(folder), "no .hydra/config.yaml beside trajectory.npz (the run's config)")
    run = load_run(folder)
    missing = [k for k in NEEDED if k not in run.trajectory]
    if missing:
        raise ConfigError(str(run.folder / "trajectory.npz"), f"lacks the arrays {', '.join(missing)}")
    if run.steps < 2:
        raise ConfigError(str(run.folder), f"the trajectory has {run.steps} step(s); at least 2 are needed")
    return run


def stream(run: Run, device: torch.device) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The normalised ``SM (A, T, 6)`` and each device's targets ``(A, T, D)``, as the agent saw them."""
    from selfdev_torch.run import instantiate

    env = instantiate(run.cfg.env, "env")
    normalise = Normalisation(env.motor_ranges, env.sensory_ranges, device)

    def stack(keys: tuple[str, ...]) -> torch.Tensor:
        return torch.from_numpy(np.stack([run.trajectory[k] for k in keys], axis=-1)).to(device)

    m, s = normalise.motor(stack(MOTOR)), normalise.sensory(stack(SENSORY))
    return torch.cat([m, s], dim=-1), {"m": m, "s": s, "motiv": stack(MOTIVATION)}


def devices(factory: Any, agents: int, seed: int, names: list[str], device: torch.device) -> Devices:
    """The devices ``names`` built by ``factory`` for ``agents`` agents, as the run's agent built them."""
    return build_devices(
        Devices(factory, factory, factory), AgentRNG.for_population(seed, agents, device), tuple(names)
    )


def replay(predictors: Devices, sm: torch.Tensor, targets: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Predict-then-learn over the stream; each built device's errors ``(A, T−1)`` (steps 1…T−1)."""
    agents, steps = sm.shape[:2]
    built = {name: p for name, p in zip(DEVICES, predictors, strict=True) if p is not None}
    errors = {name: torch.empty(agents, steps - 1, device=sm.device) for name in built}
    states = {name: p.initial_state(agents) for name, p in built.items()}
    for t in range(steps - 1):
        x = sm[:, t]  # SM(t) (A, 6)
        for name, predictor in built.items():
            error, states[name] = predictor.learn(x, targets[name][:, t + 1], states[name])
            errors[name][:, t] = error
    return {name: e.detach().cpu().numpy() for name, e in errors.items()}


def recorded(run: Run, names: list[str]) -> dict[str, np.ndarray]:
    """The errors the run logged, steps 1 … T−1 (absent arrays are left out)."""
    return {d: run.trajectory[f"error_{d}"][:, 1:] for d in names if f"error_{d}" in run.trajectory}


def scores(errors: np.ndarray) -> dict[str, tuple[float, float]]:
    """Mean over steps, final mean and AUC of ``errors (A, T−1)``: each mean ± CI over agents."""
    tail = tail_rows(errors.shape[1] + 1)  # rows of the trajectory, row 0 included
    per_agent = {"mean": errors.mean(1), "final": errors[:, -tail:].mean(1), "auc": area(errors)}
    return {key: (float(m), float(ci)) for key, (m, ci) in ((k, mean_ci(v)) for k, v in per_agent.items())}


def config_key(run: Run) -> str:
    """What a run computed, as text: its config without seed, agents, device, threads, name, log."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(run.cfg, resolve=False)
    assert isinstance(cfg, dict)
    for key in ("seed", "agents", "device", "threads", "name", "log", "hydra"):
        cfg.pop(key, None)
    return OmegaConf.to_yaml(OmegaConf.create(cfg))


def summary_rows(results: list[tuple[Run, str, dict[str, np.ndarray]]], pool: bool = False) -> list[dict]:
    """One row per run (or, pooled, per all runs), predictor and device, with :func:`scores`.

    Pooling takes the agents of all runs as one population: the runs must have the same length;
    :func:`pool_warning` says when they differ in more than their seeds.
    """
    if pool and len({run.steps for run, _, _ in results}) > 1:
        raise ConfigError("--pool", "the runs differ in length; pool only runs of the same steps")
    populations: dict[tuple[str, str, str], list[np.ndarray]] = {}
    for run, label, errors in results:
        for device, values in errors.items():
            key = ("all", label, device) if pool else (str(run.folder), label, device)
            populations.setdefault(key, []).append(values)
    rows = []
    for (name, label, device), parts in populations.items():
        values = np.concatenate(parts)  # (agents of all its runs, T − 1)
        row: dict[str, Any] = {"run": name, "predictor": label, "device": device, "agents": values.shape[0]}
        row["steps"] = values.shape[1]
        for score, (mean, ci) in scores(values).items():
            row[score], row[f"{score}_ci"] = mean, ci
        rows.append(row)
    return rows


def pool_warning(runs: list[Run]) -> str | None:
    """What pooling ``runs`` would mix beyond seeds (e.g. a multirun over two predictors), or None."""
    configs: dict[str, Run] = {}
    for run in runs:
        configs.setdefault(config_key(run), run)
    if len(configs) < 2:
        return None
    first, second = list(configs.values())[:2]
    predictors = {str(r.cfg.get("predictor", {}).get("_target_", "?")).rpartition(".")[2] for r in runs}
    what = f"predictors {', '.join(sorted(predictors))}" if len(predictors) > 1 else "configs"
    return (
        f"--pool: the runs differ in more than their seeds ({what}; e.g. {first.folder} and "
        f"{second.folder}): their agents are averaged together"
    )
