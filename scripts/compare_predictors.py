"""Closed-loop comparison of prediction devices: predictors × experiments × seeds.

Runs every predictor on every experiment preset, each over a number of seeds, and compares
their prediction errors (Πm, Πs, Πmotiv), final motivation values and speed:

    python scripts/compare_predictors.py --predictors prototype elman --seeds 5 --steps 1000
    python scripts/compare_predictors.py --experiments light_stability \\
        --predictors prototype "elman:hidden=24,lr=0.05" --override actuation.horizon=2
    python scripts/compare_predictors.py --multirun --seeds 3 --override hydra/launcher=joblib
    python scripts/compare_predictors.py --from-runs multirun/ outputs/   # no new runs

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

Predictors are options of conf/predictor/ with optional argument overrides:
NAME or NAME:KEY=VALUE[,KEY=VALUE...], e.g. elman:hidden=24,lr=0.05 (Hydra override values;
commas inside [...] or {...} do not split; +KEY=VALUE adds an argument, ~KEY removes one).
Experiments are the presets of conf/experiment/, or "default" for the root config alone.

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
import csv
import functools
import io
import json
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
from _comparison import (
    DEVICE_NAMES,
    DEVICES,
    PredictorSpec,
    area,
    folder_name,
    markdown_table,
    mean_ci,
    moving_mean,
    number,
    options,
    parse_spec,
    run_folders,
    tail_rows,
    with_ci,
)
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.config import compose_config, sweep_points
from selfdev_torch.outputs import write_atomic
from selfdev_torch.types import MOTIVATION, ConfigError, NonFiniteError

PROG = "compare_predictors"
DEFAULT_EXPERIMENT = "default"
FLAGS = {"agents": "--seeds", "seed": "--seed", "steps": "--steps", "experiment": "--experiments"}
IGNORED = {"agents", "seed", "device", "threads", "name"}  # do not change what a run computes
MOTIV_HEADERS = {
    "P": "P",
    "F": "F",
    "sigma_idpan": "σ_idpan",
    "sigma_idtilt": "σ_idtilt",
    "sigma_hpan": "σ_hpan",
    "sigma_htilt": "σ_htilt",
}


# --- planning and running --------------------------------------------------------------------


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
    configs = {}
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


# --- reading run folders ---------------------------------------------------------------------


@dataclass
class RunInfo:
    """What a run folder says about itself."""

    folder: Path
    experiment: str
    predictor: str
    setting: str  # the overrides that are neither predictor, experiment nor seeds
    cfg: DictConfig
    trajectory: dict[str, np.ndarray] | None = None
    metrics: dict | None = None


def describe(overrides: list[str] | None, cfg: DictConfig) -> tuple[str, str, str]:
    """``(experiment, predictor label, other overrides)`` of a run, from its overrides and config."""
    experiment, name, params, rest = None, None, [], []
    own: dict[str, list] = defaultdict(lambda: [None, []])  # device -> [name, params]
    for line in overrides or []:
        sign = line[0] if line[:1] in ("+", "~") else ""
        key, equals, value = line[len(sign) :].partition("=")
        value = value if equals else None
        if key == "experiment":
            experiment = value
        elif key == "predictor":
            name = value
        elif key.startswith("predictor."):
            params.append((sign + key.removeprefix("predictor."), value))
        elif key.startswith("predictor@predictors."):
            own[key.removeprefix("predictor@predictors.")][0] = value
        elif key.startswith("predictors."):
            device, _, argument = key.removeprefix("predictors.").partition(".")
            own[device][1].append((sign + argument, value))
        elif key in IGNORED or key == "steps" or key.startswith(("log.", "hydra")):
            continue
        else:
            rest.append(line)
    if experiment is None:
        known = overrides is None and cfg.get("name") in options("experiment")
        experiment = cfg.get("name") if known else DEFAULT_EXPERIMENT
    label = PredictorSpec(name or _option_of(cfg.predictor, params), tuple(params)).label
    for device in DEVICES:
        if device in own:
            device_name = own[device][0] or _option_of(cfg.predictors[device], own[device][1])
            label += f" [{device}: {PredictorSpec(device_name, tuple(own[device][1])).label}]"
    return experiment, label, " ".join(rest)


def _option_of(node: DictConfig, params: list) -> str:
    """The option of conf/predictor/ that, with ``params``, composes to ``node`` (else the first
    with the same ``_target_``, else the target's class name)."""
    return _option_of_yaml(OmegaConf.to_yaml(node), tuple(params))


@functools.cache
def _option_of_yaml(text: str, params: tuple) -> str:
    node = OmegaConf.create(text)
    wanted, same_target = OmegaConf.to_container(node), []
    for option in options("predictor"):
        try:
            composed = compose_config(PredictorSpec(option, tuple(params)).overrides()).predictor
        except ConfigError:
            continue
        if OmegaConf.to_container(composed) == wanted:
            return option
        if composed.get("_target_") == node.get("_target_"):
            same_target.append(option)
    return same_target[0] if same_target else str(node.get("_target_", "unknown")).rsplit(".", 1)[-1]


def read_run(folder: Path) -> RunInfo:
    cfg = OmegaConf.load(folder / ".hydra" / "config.yaml")
    overrides_file = folder / ".hydra" / "overrides.yaml"
    overrides = list(OmegaConf.load(overrides_file)) if overrides_file.is_file() else None
    info = RunInfo(folder, *describe(overrides, cfg), cfg)
    if (folder / "trajectory.npz").is_file() and (folder / "metrics.json").is_file():
        metrics = json.loads((folder / "metrics.json").read_text())
        if metrics.get("status", "complete") != "complete":  # failed or interrupted: incomplete
            return info
        with np.load(folder / "trajectory.npz") as data:
            info.trajectory = {key: data[key] for key in data.files}
        info.metrics = metrics
    return info


@dataclass
class Group:
    """The runs of one experiment, predictor, setting and length: their agents are its seeds."""

    experiment: str
    predictor: str
    setting: str
    steps: int
    seeds: list[int] = field(default_factory=list)
    arrays: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    agent_steps: int = 0
    wall_s: float = 0.0

    def add(self, run: RunInfo) -> None:
        assert run.trajectory is not None and run.metrics is not None
        agents = run.trajectory["h_pan"].shape[0]
        keep = []
        for i in range(agents):
            seed = int(run.cfg.seed) + i
            if seed in self.seeds:
                print(f"warning: {run.folder}: seed {seed} met twice; counted once", file=sys.stderr)
            else:
                self.seeds.append(seed)
                keep.append(i)
        for key in (*MOTIVATION, *(f"error_{d}" for d in DEVICES)):
            self.arrays[key].append(run.trajectory[key][keep])
        self.agent_steps += run.metrics["agents"] * run.metrics["steps"]
        self.wall_s += run.metrics["wall_s"]

    def array(self, key: str) -> np.ndarray:
        return np.concatenate(self.arrays[key])  # (seeds, steps)


def group_runs(runs: list[RunInfo]) -> list[Group]:
    groups: dict[tuple, Group] = {}
    for run in runs:
        if run.trajectory is None:
            continue
        steps = run.trajectory["h_pan"].shape[1]
        key = (run.experiment, run.predictor, run.setting, steps)
        groups.setdefault(key, Group(*key)).add(run)
    return [groups[key] for key in sorted(groups)]


# --- statistics and outputs ------------------------------------------------------------------


def statistics(group: Group) -> dict:
    """Final error and AUC per device, final motivation values: mean and CI over seeds."""
    tail = tail_rows(group.steps)
    out: dict = {"devices": {}, "motivation": {}, "seeds": len(group.seeds)}
    for device in DEVICES:
        errors = group.array(f"error_{device}")
        out["devices"][device] = {
            "final": mean_ci(errors[:, -tail:].mean(1)),
            "auc": mean_ci(area(errors[:, 1:])),
        }
    for key in MOTIVATION:
        out["motivation"][key] = mean_ci(group.array(key)[:, -tail:].mean(1))
    out["agent_steps_per_s"] = group.agent_steps / group.wall_s if group.wall_s > 0 else float("nan")
    return out


CSV_COLUMNS = ["experiment", "predictor", "overrides", "device", "seeds", "steps"]
CSV_COLUMNS += ["final_error", "final_error_ci", "auc", "auc_ci"]
CSV_COLUMNS += [c for key in MOTIVATION for c in (key, f"{key}_ci")] + ["agent_steps_per_s"]


def csv_text(header: list[str], rows) -> bytes:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([number(v) if isinstance(v, float) else v for v in row])
    return text.getvalue().encode()


def comparison_rows(groups: list[Group], stats: list[dict]):
    for group, stat in zip(groups, stats, strict=True):
        motivation = [float(v) for key in MOTIVATION for v in stat["motivation"][key]]
        for device in DEVICES:
            d = stat["devices"][device]
            errors = [float(d["final"][0]), float(d["final"][1]), float(d["auc"][0]), float(d["auc"][1])]
            head = [group.experiment, group.predictor, group.setting, device, stat["seeds"], group.steps]
            yield [*head, *errors, *motivation, float(stat["agent_steps_per_s"])]


def curve_rows(groups: list[Group]):
    for group in groups:
        for device in DEVICES:
            mean, ci = mean_ci(group.array(f"error_{device}")[:, 1:])
            for t in range(len(mean)):
                yield [group.experiment, group.predictor, group.setting, device, t + 1, mean[t], ci[t]]


def markdown(groups: list[Group], stats: list[dict], failed: list[str]) -> str:
    show = any(g.setting for g in groups)
    first = ["experiment", "predictor", *(["overrides"] if show else [])]

    def head(g: Group) -> list[str]:
        return [g.experiment, g.predictor, *([g.setting] if show else [])]

    errors = markdown_table(
        [*first, "device", "seeds", "steps", "final error", "AUC"],
        (
            [*head(g), DEVICE_NAMES[d], s["seeds"], g.steps]
            + [with_ci(*s["devices"][d]["final"]), with_ci(*s["devices"][d]["auc"], 2)]
            for g, s in zip(groups, stats, strict=True)
            for d in DEVICES
        ),
    )
    motivation = markdown_table(
        [*first, "seeds", *MOTIV_HEADERS.values(), "agent-steps/s"],
        (
            [*head(g), s["seeds"], *(with_ci(*s["motivation"][k], 3) for k in MOTIV_HEADERS)]
            + [f"{s['agent_steps_per_s']:,.0f}"]
            for g, s in zip(groups, stats, strict=True)
        ),
    )
    note = (
        "Mean ± 95% CI over seeds (t-based; no ± for one seed). Final: mean over the last 10% of "
        "the steps (max(1, T // 10)). AUC: trapezoidal area under the error curve over steps "
        "1 … T−1 (error × steps). Errors are mean absolute errors in normalised units.\n"
    )
    text = f"# Predictor comparison\n\n{note}\n## Prediction error\n\n{errors}\n"
    text += f"## Final motivation and speed\n\n{motivation}"
    if failed:
        text += "\n## Failed or incomplete runs (not complete, or no trajectory.npz or metrics.json)\n\n"
        text += "".join(f"- {line}\n" for line in failed)
    return text


def plot(groups: list[Group], path: Path, smooth: int | None, yscale: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    experiments = sorted({g.experiment for g in groups})
    lines = sorted({(g.predictor, g.setting) for g in groups})
    colours = plt.get_cmap("tab10" if len(lines) <= 10 else "tab20")
    alpha = 0.2 if len(lines) <= 3 else 0.08  # many bands: fainter, so the lines stay readable
    titles = {
        "m": r"$\Pi_\mathrm{m}$: M(t) from SM(t−1)",
        "s": r"$\Pi_\mathrm{s}$: S(t) from SM(t−1)",
        "motiv": r"$\Pi_\mathrm{motiv}$: Motiv(t) from SM(t−1)",
    }
    rc = {"font.size": 7, "axes.titlesize": 7.5, "legend.fontsize": 7, "lines.linewidth": 1}
    windows = set()
    means: dict[tuple[int, int], list[np.ndarray]] = defaultdict(list)  # the lines of each panel
    with plt.rc_context(rc):
        fig, axes = plt.subplots(
            len(experiments), 3, figsize=(7.0, 0.5 + 1.75 * len(experiments)), squeeze=False
        )
        for group in groups:
            row = experiments.index(group.experiment)
            index = lines.index((group.predictor, group.setting))
            window = smooth or max(1, group.steps // 100)
            windows.add(window)
            label = group.predictor + (f" ({group.setting})" if group.setting else "")
            for col, device in enumerate(DEVICES):
                errors = moving_mean(group.array(f"error_{device}")[:, 1:], window)
                mean, ci = mean_ci(errors)
                steps = np.arange(1, group.steps)
                ax = axes[row, col]
                ax.plot(steps, mean, color=colours(index), label=label)
                means[row, col].append(mean)
                ax.fill_between(steps, mean - ci, mean + ci, color=colours(index), alpha=alpha, lw=0)
        smoothing = " (smoothed)" if len(windows) > 1 else ""
        if windows == {window} and window > 1:
            smoothing = f" (moving mean over {window} steps)"
        for row, experiment in enumerate(experiments):
            for col, device in enumerate(DEVICES):
                ax = axes[row, col]
                ax.set_yscale(yscale)
                ax.set_ylim(*_limits(means[row, col], yscale))  # from the lines: bands may be wide
                ax.grid(True, which="major", alpha=0.3, lw=0.5)
                if row == 0:
                    ax.set_title(titles[device])
                if col == 0:
                    ax.set_ylabel(f"{experiment}\nprediction error")
                if row == len(experiments) - 1:
                    ax.set_xlabel(f"time step t{smoothing if col == 1 else ''}")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        for ax in axes.flat:  # every line, each once, in a fixed order
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        order = sorted(range(len(labels)), key=lambda i: labels[i])
        height = fig.get_figheight()
        fig.legend(
            [handles[i] for i in order],
            [labels[i] for i in order],
            loc="upper center",
            ncol=min(len(labels), 4),
            frameon=False,
            title="mean over seeds, 95% CI band",
        )
        legend_rows = (len(labels) + 3) // 4
        fig.tight_layout(rect=(0, 0, 1, 1 - (0.3 + 0.14 * legend_rows) / height))
        write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=120))
        plt.close(fig)


def _limits(lines: list[np.ndarray], yscale: str) -> tuple[float, float]:
    values = np.concatenate(lines) if lines else np.array([1.0])
    values = values[np.isfinite(values)]
    if yscale == "log":
        positive = values[values > 0]
        if len(positive) == 0:
            return 1e-3, 1.0
        top = float(positive.max())
        low = max(float(np.percentile(positive, 1)), top * 1e-4)  # no lone dips; 4 decades at most
        return low / 1.5, top * 1.5
    top = float(values.max()) if len(values) else 1.0
    return 0.0, top * 1.1 if top > 0 else 1.0


def write_outputs(out: Path, groups: list[Group], failed: list[str], args: argparse.Namespace) -> str:
    stats = [statistics(g) for g in groups]
    out.mkdir(parents=True, exist_ok=True)
    rows = comparison_rows(groups, stats)
    write_atomic(out / "comparison.csv", lambda f: f.write(csv_text(CSV_COLUMNS, rows)))
    curve_header = ["experiment", "predictor", "overrides", "device", "step", "mean", "ci"]
    write_atomic(out / "curves.csv", lambda f: f.write(csv_text(curve_header, curve_rows(groups))))
    text = markdown(groups, stats, failed)
    write_atomic(out / "comparison.md", lambda f: f.write(text.encode()))
    plot(groups, out / "comparison.png", args.smooth, args.yscale)
    return text


# --- command line ----------------------------------------------------------------------------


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


def fail(message: str, status: int = 2) -> None:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.exit(status)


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
    text = write_outputs(args.out, groups, failed, args)
    print(text, end="")
    print(f"outputs: {args.out}")
    return 3 if failed or run_errors else 0


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    try:
        status = compare(args)
    except ConfigError as error:
        fail(str(error))
    sys.exit(status)


if __name__ == "__main__":
    main()
