"""Closed-loop comparison runs (``scripts/compare_predictors.py``): one job per predictor and
experiment, over all seeds, preflighted (every config composed and built) before any runs, then
run in this process (one population run, agents = seeds) or as a Hydra multirun of the app.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.comparison import PredictorSpec, folder_name
from selfdev_torch.config import compose_config, sweep_points
from selfdev_torch.types import ConfigError, NonFiniteError

DEFAULT_EXPERIMENT = "default"  # the root config alone, no preset
FLAGS = {"agents": "--seeds", "seed": "--seed", "steps": "--steps", "experiment": "--experiments"}


@dataclass(frozen=True)
class Job:
    """One predictor on one experiment, over all seeds."""

    experiment: str
    spec: PredictorSpec

    def folder(self, out: Path) -> Path:
        return out / "runs" / self.experiment / folder_name(self.spec.label)

    def overrides(self, args: argparse.Namespace, agents: int, seed: str) -> list[str]:
        preset = [] if self.experiment == DEFAULT_EXPERIMENT else [f"experiment={self.experiment}"]
        steps = [] if args.steps is None else [f"steps={args.steps}"]
        return [*preset, *self.spec.overrides(), f"agents={agents}", f"seed={seed}", *steps, *args.override]


def check_overrides(overrides: list[str], multirun: bool) -> None:
    """Free overrides may not set what the script's own flags set."""
    for line in overrides:
        key = line.lstrip("+~").partition("=")[0]
        if key in FLAGS:
            raise ConfigError(f"--override {line}", f"set {key} with {FLAGS[key]}")
        if key == "predictor" or key.startswith("predictor."):
            raise ConfigError(f"--override {line}", "set the predictor with --predictors NAME[:KEY=VALUE]")
        if key.startswith("hydra") and not multirun:
            raise ConfigError(f"--override {line}", "hydra settings apply only with --multirun")
    if not multirun:
        try:
            parsed = OverridesParser.create().parse_overrides(overrides)
        except HydraException as error:
            raise ConfigError("--override", f"cannot parse: {str(error).splitlines()[0]}") from None
        for override in parsed:
            if override.is_sweep_override():
                raise ConfigError(f"--override {override.input_line}", "a sweep needs --multirun")


def preflight(jobs: list[Job], args: argparse.Namespace) -> dict[Job, DictConfig]:
    """Composes and builds every job's config (every swept value too), before anything runs;
    returns each job's config for an in-process run."""
    from selfdev_torch.run import build

    check_overrides(args.override, args.multirun)
    configs: dict[Job, DictConfig] = {}
    for job in jobs:
        if job.folder(args.out).exists():
            raise ConfigError(str(job.folder(args.out)), "exists already; choose another --out")
        overrides = [o for o in job.overrides(args, args.seeds, str(args.seed)) if not o.startswith("hydra")]
        try:
            points = sweep_points(overrides) if args.multirun else [overrides]
            for k, point in enumerate(points):
                cfg = compose_config(point)
                configs[job] = configs.get(job, cfg) if k else cfg
                build(cfg)
        except ConfigError as error:
            raise ConfigError(f"{job.experiment} / {job.spec.label}: {error.key}", error.message) from None
        except HydraException as error:  # e.g. an override that does not parse
            raise ConfigError(f"{job.experiment} / {job.spec.label}", str(error).splitlines()[0]) from None
    return configs


def run_in_process(job: Job, cfg: DictConfig, args: argparse.Namespace) -> str | None:
    """One population run (agents = seeds) into the job's folder; returns an error or None."""
    from selfdev_torch.run import run

    folder = job.folder(args.out)
    overrides = job.overrides(args, args.seeds, str(args.seed))
    (folder / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), folder / ".hydra" / "overrides.yaml")
    try:
        metrics = run(cfg, folder)
    except NonFiniteError as error:
        return f"{error} (run folder: {folder})"
    print(f"  {metrics['wall_s']:.1f} s, {metrics['agent_steps_per_s']:,.0f} agent-steps/s → {folder}")
    return None


def run_multirun(job: Job, args: argparse.Namespace) -> str | None:
    """The job as a Hydra multirun of the app, one job per seed; returns an error or None."""
    seeds = ",".join(str(args.seed + i) for i in range(args.seeds))
    overrides = job.overrides(args, 1, seeds)
    own = ["experiment", "agents", "steps", *(o.partition("=")[0] for o in job.spec.overrides())]
    subdir = f"{job.experiment}/{folder_name(job.spec.label)}/${{hydra.job.override_dirname}}"
    command = [
        sys.executable,
        "-m",
        "selfdev_torch",
        "-m",
        *overrides,
        f"hydra.sweep.dir={_quote(str((args.out / 'runs').resolve()))}",
        f"hydra.sweep.subdir={_quote(subdir)}",
        f"hydra.job.config.override_dirname.exclude_keys=[{','.join(k.lstrip('+~') for k in own)}]",
    ]
    sys.stdout.flush()
    result = subprocess.run(command, check=False)
    if result.returncode != 0:
        return f"{job.experiment} / {job.spec.label}: selfdev-run -m exited with status {result.returncode}"
    return None


def _quote(value: str) -> str:
    """A Hydra override value in single quotes (interpolations inside still resolve)."""
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


def run_jobs(configs: dict[Job, DictConfig], args: argparse.Namespace) -> list[str]:
    errors = []
    for i, (job, cfg) in enumerate(configs.items(), start=1):
        mode = "multirun" if args.multirun else f"{args.seeds} seeds as agents"
        print(f"[{i}/{len(configs)}] {job.experiment} / {job.spec.label} ({mode})", flush=True)
        error = run_multirun(job, args) if args.multirun else run_in_process(job, cfg, args)
        if error:
            print(f"  failed: {error}", file=sys.stderr)
            errors.append(error)
    return errors
