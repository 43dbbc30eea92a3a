"""Prequential evaluation of prediction devices on a recorded trajectory.

Replays a run's sensorimotor stream through any predictors, predict-then-learn, and scores the
online error each would have made on the data the agent saw (closed loop: compare_predictors.py).

    .venv/bin/python scripts/evaluate_predictors.py outputs/default/<date_time> \\
        --predictors prototype elman "elman:hidden=24,lr=0.05" --out outputs/prequential
    .venv/bin/python scripts/evaluate_predictors.py multirun/default/<date_time> --devices s motiv --pool

The replay is selfdev_torch.prequential: the stream normalised and the devices built and
seeded by the same code as the agent's, so a predictor of the run's own config reproduces the
run's recorded errors (prequential.csv's "recorded" rows).

Predictors (default: every option of conf/predictor/) are options with optional overrides:
NAME or NAME:KEY=VALUE[,KEY=VALUE...], e.g. elman:hidden=24,lr=0.05 (Hydra override values;
commas inside [...] or {...} do not split; +KEY=VALUE adds an argument, ~KEY removes one).

Outputs, in --out:
  prequential.csv  one row per run, predictor, device, agent and step: run, predictor, device,
                   agent, seed, step, error ("recorded": the run's own; --no-recorded drops it),
                   in the order given, 9 significant digits: the same inputs, the same bytes.
  summary.csv      per run (--pool: all runs together), predictor and device: mean error over
                   steps 1 ... T-1, over the last 10% (as metrics.json's "final") and the area
                   under the error curve, each mean ± 95% CI over agents (nan for one agent).
  summary.md       the same table in markdown; it is also printed.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from datetime import datetime
from pathlib import Path

import numpy as np
import torch

from selfdev_torch import prequential
from selfdev_torch.comparison import (
    DEVICE_NAMES,
    PredictorSpec,
    markdown_table,
    number,
    options,
    parse_spec,
    run_folders,
    with_ci,
)
from selfdev_torch.config import compose_config
from selfdev_torch.outputs import write_atomic
from selfdev_torch.predictors.base import DEVICES
from selfdev_torch.run import instantiate, resolve_device
from selfdev_torch.runs import Run
from selfdev_torch.types import ConfigError

PROG = "evaluate_predictors"
RECORDED = "recorded"
Results = list[tuple[Run, str, dict[str, np.ndarray]]]


def factory_of(spec: PredictorSpec, names: list[str], device: torch.device):
    """The predictor factory of a spec, checked by building it for one agent."""
    try:
        factory = instantiate(compose_config(spec.overrides()).predictor, "predictor")
        prequential.devices(factory, 1, 0, names, device)
    except (ConfigError, TypeError, ValueError) as error:
        raise ConfigError(f"--predictors {spec.label}", str(error)) from None
    return factory


def write_errors(path: Path, results: Results) -> None:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["run", "predictor", "device", "agent", "seed", "step", "error"])
    for run, label, errors in results:
        for device, values in errors.items():
            for agent, row in enumerate(values):
                for t, error in enumerate(row, start=1):
                    writer.writerow(
                        [str(run.folder), label, device, agent, run.seed + agent, t, number(error)]
                    )
    write_atomic(path, lambda f: f.write(text.getvalue().encode()))


SUMMARY_COLUMNS = ["run", "predictor", "device", "agents", "steps", "mean", "mean_ci"]
SUMMARY_COLUMNS += ["final", "final_ci", "auc", "auc_ci"]
NOTE = (
    "Prequential error (mean absolute error before each update, normalised units) over steps "
    "1 … T−1; last 10%: the final max(1, T // 10) steps; AUC: trapezoidal area under the error "
    "curve (error × steps). Mean ± 95% CI over agents (t-based; no ± for one agent). "
    f"`{RECORDED}`: the errors the run itself logged.\n"
)


def write_summary(out: Path, rows: list[dict]) -> str:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(SUMMARY_COLUMNS)
    for row in rows:
        writer.writerow([number(v) if isinstance(v, float) else v for v in (row[c] for c in SUMMARY_COLUMNS)])
    write_atomic(out / "summary.csv", lambda f: f.write(text.getvalue().encode()))
    headers = ["run", "predictor", "device", "agents", "mean error", "last 10%", "AUC"]
    cells = (
        [r["run"], r["predictor"], DEVICE_NAMES[r["device"]], r["agents"], with_ci(r["mean"], r["mean_ci"])]
        + [with_ci(r["final"], r["final_ci"]), with_ci(r["auc"], r["auc_ci"], 2)]
        for r in rows
    )
    table = markdown_table(headers, cells)
    markdown = f"# Prequential evaluation\n\n{NOTE}\n{table}"
    write_atomic(out / "summary.md", lambda f: f.write(markdown.encode()))
    return table


def parser() -> argparse.ArgumentParser:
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
        f"{', '.join(options('predictor'))} (conf/predictor/); default: all of them",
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
    p.add_argument("--no-recorded", action="store_true", help=f"leave out the '{RECORDED}' rows")
    p.add_argument(
        "--pool",
        action="store_true",
        help="summarise the agents of all runs together (run 'all'), e.g. the one-agent runs of a "
        "seed multirun; the runs must differ only in their seeds. prequential.csv is unchanged",
    )
    p.add_argument("--device", default="cpu", help="torch device of the replay: cpu, cuda, cuda:<i>")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    return p


def evaluate(args: argparse.Namespace) -> None:
    device = resolve_device(args.device)
    torch.set_num_threads(max(1, args.threads))
    names = [d for d in DEVICES if d in args.devices]
    specs = list(dict.fromkeys(parse_spec(text) for text in args.predictors or options("predictor")))
    factories = [(spec, factory_of(spec, names, device)) for spec in specs]  # all build, before any work
    runs = [prequential.load(folder) for folder in run_folders(args.runs)]
    results: Results = []
    for run in runs:
        sm, targets = prequential.stream(run, device)
        if not args.no_recorded:
            results.append((run, RECORDED, prequential.recorded(run, names)))
        for spec, factory in factories:
            predictors = prequential.devices(factory, run.agents, run.seed, names, device)
            results.append((run, spec.label, prequential.replay(predictors, sm, targets)))
    if args.pool and (warning := prequential.pool_warning(runs)):
        sys.stderr.write(f"{PROG}: warning: {warning}\n")
    rows = prequential.summary_rows(results, args.pool)
    out = args.out or Path("outputs/prequential") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    out.mkdir(parents=True, exist_ok=True)
    write_errors(out / "prequential.csv", results)
    print(write_summary(out, rows), end="")
    print(f"outputs: {out}")


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    try:
        evaluate(args)
    except ConfigError as error:
        sys.stderr.write(f"{PROG}: error: {error}\n")
        sys.exit(2)


if __name__ == "__main__":
    main()
