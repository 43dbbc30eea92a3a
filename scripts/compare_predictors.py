"""Closed-loop comparison of prediction devices: predictors × experiments × seeds.

Runs every predictor on every experiment preset, each over a number of seeds, and compares
their prediction errors (Πm, Πs, Πmotiv), final motivation values and speed:

    .venv/bin/python scripts/compare_predictors.py --predictors prototype elman --seeds 5 --steps 1000
    .venv/bin/python scripts/compare_predictors.py --experiments light_stability \\
        --predictors prototype "elman:hidden=24,lr=0.05" --override actuation.horizon=2
    .venv/bin/python scripts/compare_predictors.py --multirun --seeds 3 --override hydra/launcher=joblib
    .venv/bin/python scripts/compare_predictors.py --from-runs multirun/ outputs/   # no new runs

By default the seeds of one predictor and experiment are the agents of one population run
(agents=<seeds> seed=<first>; agent i is the run with seed first+i), run in this process
through selfdev_torch.run.run into <out>/runs/<experiment>/<predictor>/, an ordinary run
folder (trajectory.npz, metrics.json, tb/, .hydra/config.yaml and overrides.yaml). With
--multirun, each predictor and experiment is a Hydra multirun of the app instead (`python -m
selfdev_torch -m ... seed=<first>,...,<last> agents=1`, in a subprocess), one job per seed
in <out>/runs/<experiment>/<predictor>/seed=<s>/; Hydra launchers (joblib, submitit) then
apply. Both give the same numbers (a population equals its agents run alone).

--from-runs reads existing run folders instead: every folder below the paths given that holds
.hydra/config.yaml (with trajectory.npz and metrics.json; folders without them are listed as
failed or incomplete). Each run's experiment and predictor come from its .hydra/overrides.yaml
(experiment=..., predictor=..., predictor.<key>=..., and per-device predictor@predictors.<d>
overrides, shown as "[d: ...]"), else from its config. Runs are grouped by experiment,
predictor, steps and their remaining overrides (shown in an "overrides" column when any are
set; seed, agents, device, threads, name, log.* and hydra.* do not count); the agents of all
runs of a group are its seeds (a seed met twice counts once, with a warning). --predictors and
--experiments, when given, select groups. The in-process and --multirun modes write their
runs, then aggregate them exactly this way, so --from-runs on <out>/runs gives the same tables.

Predictors: NAME or NAME:KEY=VALUE[,KEY=VALUE...] of conf/predictor/ (selfdev_torch.comparison).
Experiments: the presets of conf/experiment/, or "default" for the root config alone.

Outputs, in --out (rows sorted by experiment, predictor, overrides; devices m, s, motiv):
  comparison.csv  one row per experiment, predictor and device: seeds, steps, the final
                  prediction error (mean over the last max(1, T // 10) steps, as metrics.json)
                  and the area under the error curve (trapezoidal over steps 1 ... T-1: row 0 of
                  the error arrays holds 1 by convention), each as mean and 95% CI half-width
                  over seeds; the final P, F, sigma_* (mean over the same last steps) with their
                  CIs; agent_steps_per_s (all agent-steps of the group's runs / their wall time).
                  CI = t_{0.975, n-1} * sd / sqrt(n) over the n seeds; nan for one seed.
  curves.csv      the error curves: mean and CI over seeds per step (unsmoothed).
  comparison.md   the tables: prediction error per device, then final motivation and speed.
  comparison.png  error curves over time, mean over seeds with 95% CI bands (smoothed by a
                  trailing moving mean, --smooth): one row per experiment, one panel per
                  device, one line per predictor.
Exit status: 0; 2 for a wrong argument or config value (nothing run, no files); 3 when some
run failed (e.g. a NaN), after writing the outputs of the others.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path

from selfdev_torch.closed_loop import DEFAULT_EXPERIMENT, Job, preflight, run_jobs
from selfdev_torch.comparison import PredictorSpec, group_runs, options, parse_spec, read_run, run_folders
from selfdev_torch.comparison_report import write_outputs
from selfdev_torch.types import ConfigError

PROG = "compare_predictors"


def parser() -> argparse.ArgumentParser:
    predictors, experiments = options("predictor"), options("experiment")
    p = argparse.ArgumentParser(
        prog="compare_predictors.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--predictors",
        nargs="+",
        default=None,
        metavar="SPEC",
        help=f"predictors: NAME or NAME:KEY=VALUE[,KEY=VALUE...], NAME one of {', '.join(predictors)} "
        "(conf/predictor/); default: all of them (with --from-runs: every predictor found)",
    )
    p.add_argument(
        "--experiments",
        nargs="+",
        default=None,
        metavar="NAME",
        help=f"experiment presets: {', '.join(experiments)} (conf/experiment/) or "
        f"{DEFAULT_EXPERIMENT} (no preset); default: the {len(experiments)} presets "
        "(with --from-runs: every experiment found)",
    )
    p.add_argument("--seeds", type=int, default=5, help="seeds per predictor and experiment (default 5)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0): seeds are seed … seed+n−1")
    p.add_argument("--steps", type=int, default=None, help="time steps per run (default: the config's)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder: runs/, comparison.csv, curves.csv, comparison.md, comparison.png "
        "(default: outputs/comparison/<date_time>)",
    )
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        "--from-runs",
        nargs="+",
        type=Path,
        default=None,
        metavar="DIR",
        help="read the run folders below these folders instead of running (ignores --seeds, --seed, "
        "--steps, --override)",
    )
    source.add_argument(
        "--multirun",
        action="store_true",
        help="run each predictor and experiment as a Hydra multirun of the app (selfdev-run -m, in a "
        "subprocess), one job per seed, instead of one in-process population run",
    )
    p.add_argument(
        "--override",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        help="extra Hydra overrides for every run, e.g. actuation.horizon=2 (repeatable; not agents, "
        "seed, steps, experiment or predictor, which have their own flags; hydra.* and sweeps "
        "a=1,2 only with --multirun)",
    )
    p.add_argument(
        "--smooth",
        type=int,
        default=None,
        metavar="W",
        help="moving-mean window of the plotted curves, steps (default: steps // 100, at least 1; 1: raw)",
    )
    p.add_argument(
        "--yscale", choices=("log", "linear"), default="log", help="y axis of the figure (default log)"
    )
    return p


def selected(args: argparse.Namespace) -> tuple[list[PredictorSpec] | None, list[str] | None]:
    specs = None if args.predictors is None else list(dict.fromkeys(map(parse_spec, args.predictors)))
    allowed = [*options("experiment"), DEFAULT_EXPERIMENT]
    for name in args.experiments or []:
        if name not in allowed:
            raise ConfigError(f"--experiments {name}", f"no such preset; allowed: {', '.join(allowed)}")
    experiments = None if args.experiments is None else list(dict.fromkeys(args.experiments))
    return specs, experiments


def compare(args: argparse.Namespace) -> int:
    specs, experiments = selected(args)
    if args.seeds < 1 or args.seed < 0 or (args.steps is not None and args.steps < 2):
        raise ConfigError("--seeds/--seed/--steps", "need --seeds >= 1, --seed >= 0, --steps >= 2")
    if args.smooth is not None and args.smooth < 1:
        raise ConfigError("--smooth", f"must be >= 1, got {args.smooth}")
    args.out = args.out or Path("outputs/comparison") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    run_errors = []
    if args.from_runs is None:
        specs = specs or [parse_spec(name) for name in options("predictor")]
        experiments = experiments or options("experiment")
        jobs = [Job(e, s) for e in experiments for s in specs]
        configs = preflight(jobs, args)
        start = time.perf_counter()
        run_errors = run_jobs(configs, args)
        print(f"{len(jobs)} jobs in {time.perf_counter() - start:.1f} s")
        sources = [args.out / "runs"]
    else:
        sources = args.from_runs
    runs = [read_run(folder) for folder in run_folders(sources, require_trajectory=False)]
    if specs is not None:
        runs = [r for r in runs if r.predictor in {s.label for s in specs}]
    if experiments is not None:
        runs = [r for r in runs if r.experiment in experiments]
    failed = [f"{r.experiment} / {r.predictor}: {r.folder}" for r in runs if r.trajectory is None]
    groups = group_runs(runs)
    if not groups:
        raise ConfigError(
            ", ".join(map(str, sources)), "no complete run found (of the predictors, experiments chosen)"
        )
    text = write_outputs(args.out, groups, failed, args.smooth, args.yscale)
    print(text, end="")
    print(f"outputs: {args.out}")
    return 3 if failed or run_errors else 0


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    try:
        status = compare(args)
    except ConfigError as error:
        sys.stderr.write(f"{PROG}: error: {error}\n")
        sys.exit(2)
    sys.exit(status)


if __name__ == "__main__":
    main()
