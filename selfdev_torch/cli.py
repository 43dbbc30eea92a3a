"""The ``selfdev-run`` app (also ``python -m selfdev_torch``): a Hydra app with a preflight.

Before Hydra creates a run folder, the preflight composes the config from the command line
(for ``-m``, every job's: each combination of the swept values), checks the sizes against the
memory and disk free, builds every part (for one agent) and checks every value, so a mistake
ends with one line naming the key and what is allowed, exit status 2, and no files. For ``-m``
it also checks that the launcher can run the jobs (``hydra/launcher=...``).

In a multirun a failed job does not stop the others: once all have run, each failure is
reported in one line naming the job by its overrides, and the exit status is the first one's
(2: config, 3: NaN/inf, 4: the run folder could not be written).

A run goes into a folder of its own: a folder that already holds a run is refused unless
``overwrite=true`` (replace it) or ``resume=DIR`` (continue it from its checkpoint). SIGINT and
SIGTERM save the run and exit 130 and 143.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
import sys
from pathlib import Path
from typing import Any, ClassVar, NoReturn

import hydra
from hydra._internal.utils import get_args_parser
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import OverrideParseException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from selfdev_torch import checkpoint
from selfdev_torch.config import CONF, compose_config, sweep_points
from selfdev_torch.types import MOTIVATION, ConfigError, NonFiniteError

__all__ = ["CONF", "compose_config", "main", "preflight", "sweep_points", "task"]
EXIT_CONFIG, EXIT_NONFINITE, EXIT_OUTPUT = 2, 3, 4
# what a run writes into its folder; a folder holding any of these holds a run
RUN_ENTRIES = (".hydra", "trajectory.npz", "metrics.json", checkpoint.FILE, "rows", "tb")


def fail(message: str, status: int) -> NoReturn:
    """Ends the program with one line on stderr."""
    sys.stderr.write(f"selfdev-run: error: {message}\n")
    sys.exit(status)


def preflight(overrides: list[str], multirun: bool) -> None:
    """Composes and checks the config of every job of the command line; exits with one line if
    one is wrong, naming the job's overrides in a multirun."""
    from selfdev_torch.run import check_config

    try:
        jobs = sweep_jobs(overrides) if multirun else [overrides]
    except OverrideParseException as error:
        fail(f"command line: cannot parse: {str(error).splitlines()[0]}", EXIT_CONFIG)
    if not multirun:
        refuse_sweep_without_m(overrides)
    try:
        launcher = compose_config(jobs[0], with_hydra=True).hydra.launcher if multirun else None
        remote = launcher is not None and check_launcher(launcher)
    except ConfigError as error:
        fail(str(error), EXIT_CONFIG)
    for job in jobs:
        try:
            cfg = compose_config(job)
            check_config(_on_this_machine(cfg) if remote else cfg)
            if launcher is not None:
                check_gpus(launcher, cfg)
        except ConfigError as error:
            named = f"job {' '.join(job)}: " if multirun and len(jobs) > 1 else ""
            fail(f"{named}{error}", EXIT_CONFIG)


def sweep_jobs(overrides: list[str]) -> list[list[str]]:
    """The override list of every job of ``-m overrides``: each combination of swept values,
    as Hydra's basic sweeper makes them."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    fixed = [str(o.input_line) for o in parsed if not o.is_sweep_override()]
    sweeps = [
        [f"{o.get_key_element()}={value}" for value in o.sweep_string_iterator()]
        for o in parsed
        if o.is_sweep_override()
    ]
    return [fixed + list(combination) for combination in itertools.product(*sweeps)]


def refuse_sweep_without_m(overrides: list[str]) -> None:
    """``seed=0,1`` without ``-m``: Hydra would call it an unknown key; say what it needs."""
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except OverrideParseException as error:
        fail(f"command line: cannot parse: {str(error).splitlines()[0]}", EXIT_CONFIG)
    for override in parsed:
        if override.is_sweep_override():
            line = override.input_line
            fail(
                f"{override.get_key_element()}: a comma list is a sweep; run it with -m: "
                f"selfdev-run -m {line}",
                EXIT_CONFIG,
            )


def check_launcher(launcher: DictConfig) -> bool:
    """Checks that ``hydra.launcher`` can start jobs here; True if they run on other machines."""
    if not str(launcher.get("_target_")).endswith(".SlurmLauncher"):
        return False
    if shutil.which("srun") is None:
        raise ConfigError(
            "hydra/launcher",
            "no SLURM on this machine (srun not found); submit from a cluster's login node, "
            "or run the sweep here with hydra/launcher=joblib or submitit_local",
        )
    return True


def check_gpus(launcher: DictConfig, cfg: DictConfig) -> None:
    """A job on CUDA needs a GPU, and submitit_local hides them all unless asked for one."""
    device = str(cfg.get("device"))
    local = str(launcher.get("_target_")).endswith("submitit_launcher.LocalLauncher")
    if local and device.startswith("cuda") and not launcher.get("gpus_per_node"):
        raise ConfigError(
            "device",
            f"{device!r}: submitit_local jobs see no GPU unless asked: add hydra.launcher.gpus_per_node=1",
        )


def _on_this_machine(cfg: DictConfig) -> DictConfig:
    """``cfg`` with a CUDA device replaced by the CPU, to check a SLURM job on the login node."""
    import torch

    try:
        cuda = torch.device(cfg.get("device")).type == "cuda"
    except (RuntimeError, TypeError):
        return cfg  # build() names the wrong value
    if cuda:
        cfg = cfg.copy()
        cfg.device = "cpu"
    return cfg


class JobFailed:
    """A multirun job's one-line error, returned by the job and reported by :func:`main`.

    Hydra would print a failed job's exception with lines of its own, so a job that fails
    returns one of these instead, and the other jobs run on. Every one made or unpickled in
    this process (joblib and submitit run jobs in others) is recorded in ``seen``.
    """

    seen: ClassVar[list[JobFailed]] = []

    def __init__(self, message: str, status: int) -> None:
        self.message, self.status = message, status
        JobFailed.seen.append(self)

    def __reduce__(self) -> tuple[type[JobFailed], tuple[str, int]]:
        return JobFailed, (self.message, self.status)  # unpickling calls __init__: recorded


class SweepOutputs(Callback):
    """Prints the sweep folder once a multirun has ended (submitit jobs print into their logs)."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        print(f"sweep outputs: {config.hydra.sweep.dir}")


@hydra.main(version_base="1.3", config_path=str(CONF), config_name="config")
def task(cfg: DictConfig) -> float | JobFailed:
    """One Hydra job: one run in its own folder.

    Returns the final mean reward, or, for a failed job of a multirun, its :class:`JobFailed`.
    """
    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    job = " ".join(hydra_cfg.overrides.task) if multirun else ""
    return run_and_report(cfg, Path(hydra_cfg.runtime.output_dir), multirun, job=job)


def run_and_report(
    cfg: DictConfig, out_dir: Path, multirun: bool, resume: bool = False, job: str = ""
) -> float | JobFailed:
    """Runs, and ends a failed single run with one line (a multirun job's failure is reported
    once all jobs have run); a signal ends it with 130 or 143 whatever the mode."""
    from selfdev_torch.run import Interrupted, OutputError, run

    named = f"job {job}: " if job else ""
    try:
        metrics = run(cfg, out_dir, resume=resume)
    except ConfigError as error:
        if not resume:
            _remove_run_folder(out_dir)
        return _failed(f"{named}{error}", EXIT_CONFIG, multirun)
    except NonFiniteError as error:
        saved = f"the {error.step} steps before it are saved in {out_dir}"  # type: ignore[attr-defined]
        return _failed(f"{named}{error} ({saved})", EXIT_NONFINITE, multirun)
    except OutputError as error:
        return _failed(f"{named}{error}", EXIT_OUTPUT, multirun)
    except Interrupted as stop:
        sys.stderr.write(
            f"selfdev-run: {named}{stop}: {stop.steps_done} of {cfg.steps} steps saved in {out_dir}; "
            f"continue with: selfdev-run resume={out_dir}\n"
        )
        sys.exit(128 + stop.signum)
    print("\n".join(summary(metrics, out_dir)) if not multirun else f"outputs: {out_dir}")
    return metrics["final"]["reward"]


def summary(metrics: dict[str, Any], out_dir: Path) -> list[str]:
    """The five lines a run ends with: final motivation, errors, speed, folder, TensorBoard."""
    from selfdev_torch.curiosity import EXTRA

    final = metrics["final"]
    variables = [*MOTIVATION, *(key for key in EXTRA if key in final)]  # the paper's six, then extras
    motivation = "  ".join(f"{key} {final[key]:.3f}" for key in variables)
    errors = "  ".join(f"{name} {final[f'error_{name}']:.4f}" for name in ("m", "s", "motiv"))
    speed = f"{metrics['agent_steps_per_s']:,.0f} agent-steps/s"
    size = f"{metrics['agents']} agents x {metrics['steps_done']} steps, {metrics['wall_s']:.1f} s"
    return [
        f"motivation (mean over agents, last 10% of steps): {motivation}",
        f"prediction errors (same means): {errors}",
        f"speed: {speed} ({size})",
        f"outputs: {out_dir}",
        f"tensorboard: tensorboard --logdir {out_dir / 'tb'}",
    ]


def _failed(message: str, status: int, multirun: bool) -> JobFailed:
    """Ends a single run; a multirun job's failure is reported once all jobs have run."""
    if not multirun:
        fail(message, status)
    return JobFailed(message, status)


def _remove_run_folder(out_dir: Path) -> None:
    """Deletes a run folder that holds nothing but what Hydra wrote before the run started."""
    if out_dir.is_dir() and {p.name for p in out_dir.iterdir()} <= {".hydra", "tb"}:
        shutil.rmtree(out_dir)
        parent = out_dir.parent
        while parent.name not in ("outputs", "multirun", "") and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent


# --- the run folder ------------------------------------------------------------------------


def prepare_folder(overrides: list[str], multirun: bool) -> list[str]:
    """Checks the folder the run (or sweep) goes into; returns the overrides that pin it.

    Hydra names the folder from the clock again when it starts; pinning the name checked here
    means the run goes where the check looked. A folder holding a run is refused (exit 2)
    unless ``overwrite=true``, which removes that run first.
    """
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    given = any(o.lstrip("+~").partition("=")[0] == key for o in overrides)
    try:
        cfg = compose_config(sweep_jobs(overrides)[0] if multirun else overrides, with_hydra=True)
        folder = Path(str(OmegaConf.select(cfg, key)))
        overwrite = cfg.get("overwrite")
        if not isinstance(overwrite, bool):
            raise ConfigError("overwrite", f"must be true or false, got {overwrite!r}")
        _check_writable(key, folder)
        held = _held_run(folder, multirun)
        if held and not given:  # named by the clock, and a run started in the same second
            folder, held = _unused(folder), []
        if held and not overwrite:
            other = f"or choose another {key}" if multirun else f"resume={folder} continues it"
            message = f"{folder} already holds a run ({', '.join(held)}); overwrite=true replaces it"
            raise ConfigError(key, f"{message}, {other}")
        if not multirun:
            _check_disk(key, folder, cfg)
    except ConfigError as error:
        fail(str(error), EXIT_CONFIG)
    for name in held:  # overwrite=true: the old run goes wholly, whatever else is there stays
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    if given:
        return []
    if not multirun:
        link_latest(folder)
    return [f"{key}={_quoted(str(folder))}"]


def _unused(folder: Path) -> Path:
    """``folder`` with the first suffix ``_1``, ``_2``, ... that names no existing folder."""
    n = 1
    while folder.with_name(f"{folder.name}_{n}").exists():
        n += 1
    return folder.with_name(f"{folder.name}_{n}")


def _held_run(folder: Path, multirun: bool) -> list[str]:
    """The entries of ``folder`` that belong to a run (to a sweep's jobs, for ``-m``)."""
    if not folder.is_dir():
        return []
    if multirun:
        jobs = [p.name for p in folder.iterdir() if p.is_dir() and _held_run(p, False)]
        return jobs + (["multirun.yaml"] if (folder / "multirun.yaml").exists() else [])
    return sorted(p.name for p in folder.iterdir() if p.name in RUN_ENTRIES)


def _check_writable(key: str, folder: Path) -> None:
    """The folder, or the nearest folder above it that exists, can be written to."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(key, f"cannot create {folder}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(key, f"cannot write into {existing} (permission denied); choose another {key}")


def _check_disk(key: str, folder: Path, cfg: DictConfig) -> None:
    """The rows and trajectory.npz, about two copies of ``(A, steps)`` per array, fit on the disk."""
    from selfdev_torch.sizes import GIB, disk_bytes

    existing = folder
    while not existing.exists():
        existing = existing.parent
    need, free = disk_bytes(cfg), shutil.disk_usage(existing).free
    if need > free:
        raise ConfigError(
            "steps, agents",
            f"the outputs need about {need / GIB:.1f} GiB on disk "
            f"but {free / GIB:.1f} GiB is free at {existing}",
        )


def link_latest(folder: Path) -> None:
    """``latest`` beside the run folder points at it (replaced atomically: a new link renamed)."""
    link = folder.parent / "latest"
    if link.exists() and not link.is_symlink():
        return  # a real file or folder of that name is not ours to replace
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        temporary = folder.parent / f".latest.{os.getpid()}"
        temporary.unlink(missing_ok=True)
        temporary.symlink_to(folder.name, target_is_directory=True)
        os.replace(temporary, link)
    except OSError:  # e.g. a file system without symlinks: the link is a convenience only
        pass


def _quoted(value: str) -> str:
    """An override value that Hydra's parser reads back as the same string."""
    if re.fullmatch(r"[\w./-]+", value):
        return value
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


# --- resume ----------------------------------------------------------------------------------

RESUME_WITH = ("steps", "threads", "hydra.run.dir")  # what may be given beside resume=


def resume_run(overrides: list[str]) -> None:
    """``resume=DIR``: continues the run in DIR from its checkpoint, with DIR's own config."""
    from selfdev_torch.run import check_config

    paths = [o.partition("=")[2] for o in overrides if o.lstrip("+").startswith("resume=")]
    rest = [o for o in overrides if not o.lstrip("+").startswith("resume=")]
    try:
        given = {o.get_key_element(): o.value() for o in OverridesParser.create().parse_overrides(rest)}
    except OverrideParseException as error:
        fail(f"command line: cannot parse: {str(error).splitlines()[0]}", EXIT_CONFIG)
    folder = Path(paths[-1])  # taken as it is: a sweep job's folder name holds '=' and ','
    if "hydra.run.dir" in given and Path(str(given["hydra.run.dir"])).resolve() != folder.resolve():
        fail(f"hydra.run.dir: must be the folder resumed, {folder}, or left out", EXIT_CONFIG)
    others = [key for key in given if key not in RESUME_WITH]
    if others:
        fail(
            f"{others[0]}: resume= continues a run with its own config; "
            f"only {', '.join(RESUME_WITH)} may be given with it",
            EXIT_CONFIG,
        )
    config_file = folder / ".hydra" / "config.yaml"
    if not config_file.is_file() or not checkpoint.exists(folder):
        fail(
            f"resume: {folder} holds no run to resume (it needs .hydra/config.yaml and {checkpoint.FILE})", 2
        )
    cfg = OmegaConf.load(config_file)
    if not isinstance(cfg, DictConfig):
        fail(f"resume: {config_file} is not a run's config", EXIT_CONFIG)
    for key in ("steps", "threads"):
        if key in given:
            cfg[key] = given[key]
    done = checkpoint.steps_done(folder)
    try:
        check_config(cfg)
        if cfg.steps <= done:
            raise ConfigError(
                "steps",
                f"the run in {folder} has done {done} of {cfg.steps} steps; "
                f"steps=N with N > {done} extends it",
            )
    except ConfigError as error:
        fail(str(error), EXIT_CONFIG)
    from selfdev_torch.outputs import write_atomic

    write_atomic(config_file, lambda f: f.write(OmegaConf.to_yaml(cfg).encode()))  # the steps it runs to
    run_and_report(cfg, folder, multirun=False, resume=True)


def main(argv: list[str] | None = None) -> None:
    try:
        _main(argv)
    except KeyboardInterrupt:  # Ctrl-C outside the run's loop (which saves and exits itself)
        fail("interrupted", 128 + signal.SIGINT)


def _main(argv: list[str] | None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    args, _ = get_args_parser().parse_known_args(argv)
    asks_info = args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
    if not asks_info and args.config_dir is None and args.config_path is None:
        if any(
            o.lstrip("+").partition("=")[0] == "resume" and not o.endswith("=null") for o in args.overrides
        ):
            if args.multirun:
                fail("resume: continues one run; it goes without -m", EXIT_CONFIG)
            return resume_run(args.overrides)
        preflight(args.overrides, bool(args.multirun))
        argv = argv + prepare_folder(args.overrides, bool(args.multirun))
    sys.argv = [sys.argv[0], *argv]
    JobFailed.seen.clear()
    try:
        task()
    except BrokenPipeError:  # e.g. `selfdev-run --help | head`
        sys.stderr.close()
    if JobFailed.seen:  # failed jobs of a multirun, one line each; the first one's exit status
        for job in JobFailed.seen:
            sys.stderr.write(f"selfdev-run: error: {job.message}\n")
        sys.exit(JobFailed.seen[0].status)
