"""The ``selfdev-run`` app (also ``python -m selfdev_torch``): a Hydra app with a preflight.

Before Hydra creates a run folder, the preflight composes the config from the command line
(each value of each swept key, for ``-m``), builds every part and checks every value, so a
mistake ends with one line naming the key and what is allowed, exit status 2, and no files.
For ``-m`` it also checks that the launcher can run the jobs (``hydra/launcher=...``).

In a multirun a failed job does not stop the others: once all have run, each failure is
reported in one line, and the exit status is the first one's (2: config, 3: NaN/inf).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any, ClassVar

import hydra
from hydra._internal.utils import get_args_parser
from hydra.core.hydra_config import HydraConfig
from hydra.errors import OverrideParseException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from selfdev_torch.config import CONF, compose_config, sweep_points
from selfdev_torch.types import ConfigError, NonFiniteError

__all__ = ["CONF", "compose_config", "main", "preflight", "sweep_points", "task"]
EXIT_CONFIG, EXIT_NONFINITE = 2, 3


def fail(message: str, status: int) -> None:
    """Ends the program with one line on stderr."""
    sys.stderr.write(f"selfdev-run: error: {message}\n")
    sys.exit(status)


def preflight(overrides: list[str], multirun: bool) -> None:
    """Composes and builds the config(s) of the command line; exits with one line if wrong."""
    from selfdev_torch.run import build

    try:
        points = sweep_points(overrides) if multirun else [overrides]
    except OverrideParseException as error:
        fail(f"command line: cannot parse: {str(error).splitlines()[0]}", EXIT_CONFIG)
    try:
        launcher = compose_config(points[0], with_hydra=True).hydra.launcher if multirun else None
        remote = launcher is not None and check_launcher(launcher)
        for point in points:
            cfg = compose_config(point)
            build(_on_this_machine(cfg) if remote else cfg)
            if launcher is not None:
                check_gpus(launcher, cfg)
    except ConfigError as error:
        fail(str(error), EXIT_CONFIG)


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
    from selfdev_torch.run import run

    hydra_cfg = HydraConfig.get()
    out_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        metrics = run(cfg, out_dir)
    except ConfigError as error:
        _remove_run_folder(out_dir)
        return _failed(str(error), EXIT_CONFIG, multirun)
    except NonFiniteError as error:
        return _failed(f"{error} (run folder kept for inspection: {out_dir})", EXIT_NONFINITE, multirun)
    print(f"outputs: {out_dir}")
    return metrics["final"]["reward"]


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


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    args, _ = get_args_parser().parse_known_args(argv)
    asks_info = args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
    if not asks_info and args.config_dir is None and args.config_path is None:
        preflight(args.overrides, bool(args.multirun))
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
