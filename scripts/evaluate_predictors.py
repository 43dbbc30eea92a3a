"""Prequential evaluation of prediction devices on a recorded trajectory.

Replays the sensorimotor stream of a run (its trajectory.npz) through any set of predictors,
predict-then-learn, in one pass, and scores the online error each would have made on exactly
the data the agent saw. Predictors are so compared on the same stream, independently of the
behaviour they would induce in closed loop (for that, see compare_predictors.py).

    python scripts/evaluate_predictors.py outputs/default/<date_time> \\
        --predictors prototype elman "elman:hidden=24,lr=0.05" --out prequential/
    python scripts/evaluate_predictors.py multirun/default/<date_time> --devices s motiv --pool

The stream is reconstructed as the agent built it (selfdev_torch/agent.py): M and S are mapped
to [0, 1] by the run's environment (instantiated from the run's .hydra/config.yaml) as
(x - low) / span over its motor_ranges and sensory_ranges; Motiv is already in [0, 1]. With
SM(t) = [M(t), S(t)] from row t of the trajectory, the devices learn, for t = 0 ... T-2,

    Πm: SM(t) → M(t+1)    Πs: SM(t) → S(t+1)    Πmotiv: SM(t) → Motiv(t+1),

carrying each recurrent state along. The error at step t+1 is what learn() returns: the mean
absolute error (normalised units) of the prediction made *before* the update, i.e. the
prequential error. Step t therefore scores the prediction of row t, as the error_* arrays of the
trajectory do (steps 1 ... T-1; row 0 has no prediction). All agents of the trajectory are
replayed at once as the predictor's agents, seeded as in the run: agent i with the run's
seed + i, each device on the stream AgentRNG.for_population(seed, A).child("predictor_<device>").
A predictor of the same config as the run's therefore reproduces the run's recorded errors.

Predictors (default: every option of conf/predictor/) are options with optional overrides:
NAME or NAME:KEY=VALUE[,KEY=VALUE...], e.g. elman:hidden=24,lr=0.05 (Hydra override values;
commas inside [...] or {...} do not split; +KEY=VALUE adds an argument, ~KEY removes one).

Outputs, in --out:
  prequential.csv  long format, one row per run, predictor, device, agent and step:
                   run, predictor, device, agent, seed, step, error. The predictor "recorded"
                   holds the errors the run itself logged (left out with --no-recorded).
                   Rows come in the order of the runs and predictors given, then by device
                   (m, s, motiv), agent and step; errors have 9 significant digits (a float32
                   round trip), so the same inputs give a byte-identical file.
  summary.csv      one row per run (with --pool: for all runs together), predictor and device:
                   mean error over steps 1 ... T-1, over the last 10% of the steps (as
                   metrics.json's "final") and the area under the error curve (trapezoidal,
                   step 1), each as the mean over agents and its 95% CI half-width
                   t_{0.975, A-1} * sd / sqrt(A) (nan for a single agent).
  summary.md       the same table in markdown; it is also printed.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import torch
from _comparison import (
    DEVICE_NAMES,
    DEVICES,
    PredictorSpec,
    area,
    markdown_table,
    mean_ci,
    number,
    options,
    parse_spec,
    run_folders,
    tail_rows,
    with_ci,
)
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.config import compose_config
from selfdev_torch.outputs import write_atomic
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import instantiate, resolve_device
from selfdev_torch.types import DIM_M, DIM_MOTIV, DIM_S, DIM_SM, MOTIVATION, MOTOR, SENSORY, ConfigError

PROG = "evaluate_predictors"
OUT_DIMS = {"m": DIM_M, "s": DIM_S, "motiv": DIM_MOTIV}
RECORDED = "recorded"


@dataclass
class Run:
    """A recorded run: its folder (as named on the command line), config and trajectory."""

    label: str
    cfg: DictConfig
    trajectory: dict[str, np.ndarray]

    @property
    def agents(self) -> int:
        return self.trajectory["h_pan"].shape[0]

    @property
    def steps(self) -> int:
        return self.trajectory["h_pan"].shape[1]


def load_run(folder: Path) -> Run:
    config = folder / ".hydra" / "config.yaml"
    if not config.is_file():
        raise ConfigError(str(folder), "no .hydra/config.yaml beside trajectory.npz (the run's config)")
    with np.load(folder / "trajectory.npz") as data:
        trajectory = {key: data[key] for key in data.files}
    missing = [k for k in (*MOTOR, *SENSORY, *MOTIVATION) if k not in trajectory]
    if missing:
        raise ConfigError(str(folder / "trajectory.npz"), f"lacks the arrays {', '.join(missing)}")
    run = Run(str(folder), OmegaConf.load(config), trajectory)
    if run.steps < 2:
        raise ConfigError(str(folder), f"the trajectory has {run.steps} step(s); at least 2 are needed")
    return run


def stream(run: Run, device: torch.device) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The normalised ``SM (A, T, 6)`` and each device's targets ``(A, T, D)``, as the agent saw them."""
    env = instantiate(run.cfg.env, "env")
    ranges = torch.cat([env.motor_ranges, env.sensory_ranges]).to(device)  # (6, 2)
    low, span = ranges[:, 0], ranges[:, 1] - ranges[:, 0]

    def stack(keys: tuple[str, ...]) -> torch.Tensor:
        return torch.from_numpy(np.stack([run.trajectory[k] for k in keys], axis=-1)).to(device)

    m = (stack(MOTOR) - low[:DIM_M]) / span[:DIM_M]  # (A, T, 2)
    s = (stack(SENSORY) - low[DIM_M:]) / span[DIM_M:]  # (A, T, 4)
    return torch.cat([m, s], dim=-1), {"m": m, "s": s, "motiv": stack(MOTIVATION)}


def factory_of(spec: PredictorSpec):
    """The predictor factory of a spec (``hydra.utils.instantiate`` of its composed ``predictor``)."""
    try:
        return instantiate(compose_config(spec.overrides()).predictor, "predictor")
    except ConfigError as error:
        raise ConfigError(f"--predictors {spec.label}", str(error)) from None


def build(factory, spec: PredictorSpec, agents: int, seed: int, devices, device: torch.device) -> dict:
    """One predictor per device for ``agents`` agents, seeded as the run's agent seeds them."""
    rng = AgentRNG.for_population(seed, agents, device)
    built = {}
    for name in devices:
        try:
            built[name] = factory(agents, DIM_SM, OUT_DIMS[name], rng.child(f"predictor_{name}"), device)
        except (ConfigError, TypeError, ValueError) as error:
            raise ConfigError(f"--predictors {spec.label}", str(error)) from None
    return built


def replay(predictors: dict, sm: torch.Tensor, targets: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Predict-then-learn over the stream; each device's prequential errors ``(A, T−1)`` (steps 1…T−1)."""
    agents, steps = sm.shape[:2]
    errors = {name: torch.empty(agents, steps - 1, device=sm.device) for name in predictors}
    states = {name: p.initial_state(agents) for name, p in predictors.items()}
    for t in range(steps - 1):
        x = sm[:, t]  # SM(t) (A, 6)
        for name, predictor in predictors.items():
            error, states[name] = predictor.learn(x, targets[name][:, t + 1], states[name])
            errors[name][:, t] = error
    return {name: e.detach().cpu().numpy() for name, e in errors.items()}


def recorded(run: Run, devices) -> dict[str, np.ndarray]:
    """The errors the run logged, steps 1 … T−1 (absent arrays are left out)."""
    return {d: run.trajectory[f"error_{d}"][:, 1:] for d in devices if f"error_{d}" in run.trajectory}


def scores(errors: np.ndarray) -> dict[str, tuple[float, float]]:
    """Mean over steps, final mean and AUC of ``errors (A, T−1)``: each mean ± CI over agents."""
    tail = tail_rows(errors.shape[1] + 1)  # rows of the trajectory, row 0 included
    per_agent = {"mean": errors.mean(1), "final": errors[:, -tail:].mean(1), "auc": area(errors)}
    return {key: tuple(float(v) for v in mean_ci(value)) for key, value in per_agent.items()}


# --- outputs ---------------------------------------------------------------------------------


def write_errors(path: Path, results: list[tuple[Run, str, dict[str, np.ndarray]]]) -> None:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["run", "predictor", "device", "agent", "seed", "step", "error"])
    for run, label, errors in results:
        for device, values in errors.items():
            for agent, row in enumerate(values):
                seed = run.cfg.seed + agent
                for t, error in enumerate(row, start=1):
                    writer.writerow([run.label, label, device, agent, seed, t, number(error)])
    write_atomic(path, lambda f: f.write(text.getvalue().encode()))


SUMMARY_COLUMNS = ["run", "predictor", "device", "agents", "steps", "mean", "mean_ci"]
SUMMARY_COLUMNS += ["final", "final_ci", "auc", "auc_ci"]


def summary_rows(results, pool: bool = False) -> list[dict]:
    """One row per run (or, pooled, per all runs), predictor and device."""
    populations: dict[tuple[str, str, str], list[np.ndarray]] = {}
    for run, label, errors in results:
        for device, values in errors.items():
            key = ("all", label, device) if pool else (run.label, label, device)
            populations.setdefault(key, []).append(values)
    rows = []
    for (run, label, device), parts in populations.items():
        if len({p.shape[1] for p in parts}) > 1:
            raise ConfigError("--pool", "the runs differ in length; pool only runs of the same steps")
        values = np.concatenate(parts)  # (agents of all its runs, T − 1)
        row = {"run": run, "predictor": label, "device": device, "agents": values.shape[0]}
        row["steps"] = values.shape[1]
        for key, (mean, ci) in scores(values).items():
            row[key], row[f"{key}_ci"] = mean, ci
        rows.append(row)
    return rows


def write_summary(out: Path, rows: list[dict]) -> str:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(SUMMARY_COLUMNS)
    for row in rows:
        writer.writerow([number(v) if isinstance(v, float) else v for v in (row[c] for c in SUMMARY_COLUMNS)])
    write_atomic(out / "summary.csv", lambda f: f.write(text.getvalue().encode()))
    headers = ["run", "predictor", "device", "agents", "mean error", "last 10%", "AUC"]
    table = markdown_table(
        headers,
        (
            [
                r["run"],
                r["predictor"],
                DEVICE_NAMES[r["device"]],
                r["agents"],
                with_ci(r["mean"], r["mean_ci"]),
                with_ci(r["final"], r["final_ci"]),
                with_ci(r["auc"], r["auc_ci"], 2),
            ]
            for r in rows
        ),
    )
    note = (
        "Prequential error (mean absolute error before each update, normalised units) over steps "
        "1 … T−1; last 10%: the final max(1, T // 10) steps; AUC: trapezoidal area under the error "
        "curve (error × steps). Mean ± 95% CI over agents (t-based; no ± for one agent). "
        f"`{RECORDED}`: the errors the run itself logged.\n"
    )
    markdown = f"# Prequential evaluation\n\n{note}\n{table}"
    write_atomic(out / "summary.md", lambda f: f.write(markdown.encode()))
    return table


# --- command line ----------------------------------------------------------------------------


def parser() -> argparse.ArgumentParser:
    predictors = options("predictor")
    p = argparse.ArgumentParser(
        prog="evaluate_predictors.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "runs",
        nargs="+",
        type=Path,
        metavar="RUN",
        help="run folders (with trajectory.npz and .hydra/config.yaml), trajectory.npz files, or "
        "folders searched recursively for run folders (e.g. a multirun folder); give them first, "
        "or after --, since --predictors and --devices take lists",
    )
    p.add_argument(
        "--predictors",
        nargs="+",
        default=None,
        metavar="SPEC",
        help=f"predictors to score: NAME or NAME:KEY=VALUE[,KEY=VALUE...], NAME one of "
        f"{', '.join(predictors)} (conf/predictor/); default: all of them",
    )
    p.add_argument(
        "--devices",
        nargs="+",
        choices=DEVICES,
        default=list(DEVICES),
        help="prediction devices to score: m (Πm), s (Πs), motiv (Πmotiv); default: all three",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for prequential.csv, summary.csv and summary.md "
        "(default: outputs/prequential/<date_time>)",
    )
    p.add_argument(
        "--no-recorded",
        action="store_true",
        help=f"leave out the '{RECORDED}' rows (the errors the run itself logged)",
    )
    p.add_argument(
        "--pool",
        action="store_true",
        help="summarise the agents of all runs together (run 'all'), e.g. the one-agent runs of a "
        "seed multirun; the runs must have the same length. prequential.csv is unchanged",
    )
    p.add_argument("--device", default="cpu", help="torch device of the replay: cpu, cuda, cuda:<i>")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    return p


def fail(message: str, status: int = 2) -> None:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.exit(status)


def evaluate(args: argparse.Namespace) -> None:
    device = resolve_device(args.device)
    torch.set_num_threads(max(1, args.threads))
    devices = [d for d in DEVICES if d in args.devices]
    specs = list(dict.fromkeys(parse_spec(text) for text in args.predictors or options("predictor")))
    factories = [(spec, factory_of(spec)) for spec in specs]
    for spec, factory in factories:  # every spec builds, before any work
        build(factory, spec, 1, 0, devices, device)
    runs = [load_run(folder) for folder in run_folders(args.runs)]
    results = []
    for run in runs:
        sm, targets = stream(run, device)
        if not args.no_recorded:
            results.append((run, RECORDED, recorded(run, devices)))
        for spec, factory in factories:
            predictors = build(factory, spec, run.agents, run.cfg.seed, devices, device)
            results.append((run, spec.label, replay(predictors, sm, targets)))
    rows = summary_rows(results, args.pool)
    out = args.out or Path("outputs/prequential") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    out.mkdir(parents=True, exist_ok=True)
    write_errors(out / "prequential.csv", results)
    table = write_summary(out, rows)
    print(table, end="")
    print(f"outputs: {out}")


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    try:
        evaluate(args)
    except ConfigError as error:
        fail(str(error))


if __name__ == "__main__":
    main()
