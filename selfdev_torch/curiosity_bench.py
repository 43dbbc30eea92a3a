"""The curiosity bench (docs/curiosity.md): each motivation of the lineage on ``env=noisy_tv``.

Each row runs as one population (seeds ``seed``…), the same environment and predictors (the
``disagreement`` row needs an ensemble Πs, so its Πs is one). Per agent it measures

- ``on_distractor``: the share of steps whose perceived point is the distractor;
- ``coverage``: the share of the head's pan range visited, in 10° bins;
- ``error_light``: Πs's mean error on the steps that perceive the learnable light, second half;
- ``error_distractor``: Πs's mean error on the steps that perceive the distractor (the agents
  that saw it), how much more novel the noise is than the light.

Each is reported as the agents' mean with its 95% t interval (:func:`selfdev_torch.stats.mean_ci`).
A random head (``actuation.epsilon=1``: every command drawn at random) gives the share of time on
the distractor by chance; a motivation *is captured* when its whole interval lies above the random
head's, *avoids* the noise when it lies below, else it is *as chance*.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from selfdev_torch.config import compose_config  # noqa: E402
from selfdev_torch.outputs import Recorder, png_bytes, write_atomic, write_bytes  # noqa: E402, F401
from selfdev_torch.run import Simulation, build  # noqa: E402
from selfdev_torch.stats import mean_ci  # noqa: E402

ENSEMBLE = "predictor@predictors.s=ensemble"
ROWS = {  # label: the overrides of its runs (all on env=noisy_tv)
    "increase in predictability": ("motivation=predictability",),
    "increase in familiarity": ("motivation=familiarity",),
    "learning progress": ("motivation=learning_progress",),
    "novelty": ("motivation=novelty",),
    "disagreement": ("motivation=disagreement", ENSEMBLE),
    "random head": ("actuation.epsilon=1.0",),
}
CHANCE = "random head"
METRICS = {
    "on_distractor": "time on the distractor",
    "coverage": "pan coverage",
    "error_light": "Πs error on the light",
    "error_distractor": "Πs error on the distractor",
}
PAN_BIN = 10.0  # degrees per bin of the pan coverage


def run_row(
    overrides: tuple[str, ...], steps: int, agents: int, seed: int
) -> tuple[dict[str, np.ndarray], float]:
    """One population on ``env=noisy_tv``: its trajectory ``{key: (A, steps)}`` and seconds per step."""
    cfg = compose_config(["env=noisy_tv", f"agents={agents}", f"steps={steps}", f"seed={seed}", *overrides])
    agent, env, device = build(cfg)
    simulation = Simulation(agent, env)
    recorder = Recorder(agents, steps, device, cfg.log.flush_every, keys=simulation.keys)
    began = time.perf_counter()
    simulation.run(steps, recorder, progress=False)
    recorder.flush()
    trajectory = recorder.trajectory()
    progress = agent.motivation.progress
    if (
        progress is not None
    ):  # the regions each agent's learning progress ended with, (A, steps) like the rest
        trajectory["regions"] = np.repeat(progress.active.sum(-1).cpu().numpy()[:, None], steps, 1)
    return trajectory, (time.perf_counter() - began) / steps


def measures(
    t: dict[str, np.ndarray], pan_limits: tuple[float, float] = (-90.0, 90.0)
) -> dict[str, np.ndarray]:
    """The three per-agent measures ``(A,)`` of a trajectory (module docstring)."""
    low, high = pan_limits
    bins = int(np.ceil((high - low) / PAN_BIN))
    index = np.clip(((t["h_pan"] - low) // PAN_BIN).astype(int), 0, bins - 1)
    coverage = np.array([len(np.unique(row)) / bins for row in index])
    half = t["error_s"].shape[1] // 2
    light = t["on_distractor"][:, half:] == 0
    error = np.where(light, t["error_s"][:, half:], 0.0).sum(1) / np.maximum(light.sum(1), 1)
    seen = t["on_distractor"][:, 1:] == 1  # step 0's error is 1: nothing predicted yet
    on_noise = np.where(seen, t["error_s"][:, 1:], 0.0).sum(1) / np.where(seen.any(1), seen.sum(1), np.nan)
    return {
        "on_distractor": t["on_distractor"].mean(1),
        "coverage": coverage,
        "error_light": error,
        "error_distractor": on_noise,
    }


def lp_sweep(
    steps: int, agents: int, seed: int, thresholds=(50, 100, 250), windows=(10, 20, 40)
) -> list[dict[str, Any]]:
    """Learning progress on the noisy TV for each split threshold and window (delay = window):
    the regions reached, the LP estimate's noise (std of ``LP`` over each agent's second half,
    ``LP = 2·value − 1``) and the time on the distractor; the measurements behind the defaults."""
    rows = []
    for threshold in thresholds:
        for window in windows:
            if 2 * window > threshold:
                continue
            keys = [f"motivation.learning_progress.{k}={v}" for k, v in
                    (("split_threshold", threshold), ("window", window), ("delay", window))]  # fmt: skip
            t, _ = run_row(("motivation=learning_progress", *keys), steps, agents, seed)
            half = steps // 2
            noise = (2 * t["learning_progress"][:, half:] - 1).std(1)
            values = {
                "regions": t["regions"][:, -1],
                "lp_noise": noise,
                "on_distractor": t["on_distractor"].mean(1),
            }
            rows.append({"split_threshold": threshold, "window": window, **summarise(values)})
    return rows


def summarise(values: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """``{metric: {mean, ci, per_agent, agents}}`` with the 95% half-width of :func:`mean_ci`, over
    the agents with a value (an agent that never saw the distractor has no error there: NaN)."""
    out = {}
    for key, array in values.items():
        held = array[np.isfinite(array)]
        mean, half = mean_ci(held) if len(held) else (np.nan, np.nan)
        per_agent = [_number(v) for v in array]
        out[key] = {"mean": _number(mean), "ci": _number(half), "per_agent": per_agent, "agents": len(held)}
    return out


def _number(value: float | np.ndarray) -> float | None:
    """A float for the JSON file; None for NaN (no value)."""
    return None if not np.isfinite(value) else float(value)


def run_bench(steps: int, agents: int, seed: int, rows: dict[str, tuple[str, ...]] = ROWS) -> dict[str, Any]:
    """Every row of ``rows``: its measures and seconds per step; the verdicts against chance."""
    results: dict[str, Any] = {}
    for label, overrides in rows.items():
        trajectory, per_step = run_row(overrides, steps, agents, seed)
        results[label] = {
            "overrides": list(overrides),
            "s_per_step": per_step,
            **summarise(measures(trajectory)),
        }
    return {"results": results, "verdicts": verdicts(results)}


def interval(stat: dict[str, Any]) -> tuple[float, float]:
    return stat["mean"] - stat["ci"], stat["mean"] + stat["ci"]


def against_chance(stat: dict[str, Any], chance: dict[str, Any]) -> str:
    """``captured``, ``avoids`` or ``as chance``: the share's interval above, below or across chance's."""
    (low, high), (chance_low, chance_high) = interval(stat), interval(chance)
    if low > chance_high:
        return "captured"
    if high < chance_low:
        return "avoids"
    return "as chance"


def verdicts(results: dict[str, Any]) -> dict[str, Any]:
    """Each motivation against chance, and whether novelty spends more time on the noise than
    learning progress and than the increase in predictability (intervals apart)."""
    chance = results[CHANCE]["on_distractor"]
    out: dict[str, Any] = {
        label: against_chance(row["on_distractor"], chance)
        for label, row in results.items()
        if label != CHANCE
    }
    novelty = interval(results["novelty"]["on_distractor"])
    for other in ("learning progress", "increase in predictability"):
        low, high = interval(results[other]["on_distractor"])
        out[f"novelty above {other}"] = bool(novelty[0] > high)
    return out


def table(results: dict[str, Any]) -> list[str]:
    """The markdown table: one row per motivation, mean ± 95% half-width of each measure."""
    lines = [
        "| motivation | " + " | ".join(METRICS.values()) + " | s per step |",
        "|---|" + "---|" * (len(METRICS) + 1),
    ]
    for label, row in results.items():
        cells = [_cell(row[key], len(row["on_distractor"]["per_agent"])) for key in METRICS]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {row['s_per_step'] * 1e3:.1f} ms |")
    return lines


def _cell(stat: dict[str, Any], agents: int) -> str:
    """``mean ± half-width``, with the number of agents behind it when some had no value."""
    if stat["mean"] is None:
        return "—"
    text = f"{stat['mean']:.3f} ± {stat['ci']:.3f}" if stat["ci"] is not None else f"{stat['mean']:.3f}"
    return text if stat["agents"] == agents else f"{text} ({stat['agents']} agents)"


def figure(results: dict[str, Any]) -> bytes:
    """One panel per measure: each motivation's mean, its 95% interval and the agents' values."""
    fig = Figure(figsize=(12.0, 3.6), dpi=120, layout="constrained")
    labels = list(results)
    for i, (key, title) in enumerate(METRICS.items()):
        ax = fig.add_subplot(1, len(METRICS), i + 1)
        for j, label in enumerate(labels):
            stat = results[label][key]
            values = [v for v in stat["per_agent"] if v is not None]
            ax.scatter(np.full(len(values), j), values, s=6, color="0.7", zorder=1)
            if stat["mean"] is not None:
                ax.errorbar(
                    j, stat["mean"], yerr=stat["ci"] or 0.0, fmt="o", color="tab:blue", capsize=3, zorder=2
                )
        ax.set_xticks(range(len(labels)), [label.replace("increase in ", "inc. ") for label in labels])
        ax.tick_params(axis="x", rotation=60, labelsize=7)
        ax.set_title(title, fontsize=9)
    return png_bytes(fig)


START, END = "<!-- bench:start (scripts/curiosity.py writes this part) -->", "<!-- bench:end -->"


def generated(report: dict[str, Any]) -> str:
    """The generated part of docs/curiosity.md: how it was made, the table, the verdicts."""
    meta = report["meta"]
    lines = [
        START,
        f"Made by `{meta['command']}`: {meta['agents']} agents (seeds {meta['seed']}–"
        f"{meta['seed'] + meta['agents'] - 1}) × {meta['steps']} steps per row, one population each; "
        "mean ± 95% t half-width over the agents.",
        "",
        *table(report["results"]),
        "",
        "![curiosity](figures/curiosity.png)",
        "",
        "| verdict | measured |",
        "|---|---|",
        *(f"| {label} | {value} |" for label, value in report["verdicts"].items()),
    ]
    if report.get("lp_sweep"):
        lines += [
            "",
            "Learning progress's split threshold and windows (the rows above use the defaults):",
            "",
        ]
        lines += sweep_table(report["lp_sweep"])
    lines.append(END)
    return "\n".join(lines)


def write_report(path: Path, report: dict[str, Any]) -> None:
    """Replaces the generated part of ``path`` (or writes it alone into a new file)."""
    text = path.read_text() if path.exists() else f"# Curiosity on the noisy TV\n\n{START}\n{END}\n"
    head, _, rest = text.partition(START)
    _, _, tail = rest.partition(END)
    write_atomic(path, lambda f: f.write((head + generated(report) + tail).encode()))


def sweep_table(rows: list[dict[str, Any]]) -> list[str]:
    """The learning-progress sweep as a markdown table."""
    lines = [
        "| split threshold | window = delay | regions reached | LP noise (std) | time on the distractor |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        cells = [
            f"{row[k]['mean']:.3f} ± {row[k]['ci']:.3f}" for k in ("regions", "lp_noise", "on_distractor")
        ]
        lines.append(f"| {row['split_threshold']} | {row['window']} | " + " | ".join(cells) + " |")
    return lines
