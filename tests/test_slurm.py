"""The SLURM path for real: sweeps through hydra/launcher=submitit_slurm on a live cluster.

Marked ``slurm`` (not in the default run): ``pytest -m slurm``. The sweeps use the cluster of
``$SLURM_CONF`` when it is set (CI starts one with scripts/slurm_cluster.sh), else a throwaway
one started for this module (as root). Skips when the SLURM binaries are absent.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_sweeps import ENV, check_run_folder  # tests/test_sweeps.py: the outputs contract

pytestmark = pytest.mark.slurm

ROOT = Path(__file__).resolve().parent.parent
CLUSTER = ROOT / "scripts" / "slurm_cluster.sh"
DAEMONS = ("munged", "slurmctld", "slurmd")
STEPS = 5
# what submitit and sacct print on a cluster without accounting (README: Sweeps on a cluster)
SACCT_NOISE = ("Bypassing sacct error", "Slurm accounting storage is disabled")
LAUNCHER = ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=debug", "hydra.launcher.timeout_min=5"]


def needs(programs: tuple[str, ...]) -> None:
    missing = [p for p in programs if shutil.which(p) is None]
    if missing:
        pytest.skip(f"SLURM binaries not found ({', '.join(missing)}): apt-get install slurm-wlm munge")


def needs_root() -> None:
    if os.geteuid() != 0:
        pytest.skip("starting a throwaway SLURM cluster needs root (or set SLURM_CONF to a running one)")


def cluster_script(*args: str | Path, timeout: float = 150) -> subprocess.CompletedProcess:
    command = ["bash", str(CLUSTER), *map(str, args)]
    return subprocess.run(command, env=ENV, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def slurm_env(tmp_path_factory):
    """The environment of a client of a running cluster: $SLURM_CONF's, or a new one's."""
    needs(("sbatch", "srun", "sinfo"))
    if os.environ.get("SLURM_CONF"):
        yield ENV
        return
    needs(DAEMONS)
    needs_root()
    folder = tmp_path_factory.mktemp("cluster")
    started = cluster_script("start", folder)
    assert started.returncode == 0, started.stderr
    try:
        yield {**ENV, "SLURM_CONF": str(folder / "slurm.conf")}
    finally:
        stopped = cluster_script("stop", folder)
        assert stopped.returncode == 0, stopped.stderr


def sweep(args: list[str], folder: Path, env: dict) -> subprocess.CompletedProcess:
    """``selfdev-run -m ARGS`` as SLURM jobs, into ``folder``; stderr without sacct's lines."""
    command = [sys.executable, "-m", "selfdev_torch", "-m", *args, *LAUNCHER, f"hydra.sweep.dir={folder}"]
    result = subprocess.run(command, cwd=folder.parent, env=env, capture_output=True, text=True, timeout=300)
    lines = result.stderr.splitlines()
    result.stderr = "\n".join(line for line in lines if not any(noise in line for noise in SACCT_NOISE))
    return result


def job_folders(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))


def test_sweep_runs_every_job_on_the_cluster(slurm_env, tmp_path):
    """3 jobs, 3 complete run folders, their logs in .submitit/, and one table of 3 seeds."""
    folder = tmp_path / "sweep"
    result = sweep(["seed=1,2,3", f"steps={STEPS}", "agents=1"], folder, slurm_env)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""  # nothing but the sacct lines explained in the README
    jobs = job_folders(folder)
    assert [p.name for p in jobs] == [f"{i}_agents=1,seed={i + 1},steps={STEPS}" for i in range(3)]
    for i, job in enumerate(jobs):
        assert check_run_folder(job, agents=1, steps=STEPS)["seed"] == i + 1
    logs = sorted(p.name for p in (folder / ".submitit").glob("*/*_log.*"))
    assert len(logs) == 6 and all(name.endswith(("_log.out", "_log.err")) for name in logs), logs

    table = tmp_path / "table"
    command = [sys.executable, str(ROOT / "scripts" / "compare_predictors.py"), "--from-runs", str(folder)]
    compared = subprocess.run([*command, "--out", str(table)], env=ENV, capture_output=True, text=True)
    assert compared.returncode == 0, compared.stderr
    with open(table / "comparison.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [(row["device"], row["seeds"]) for row in rows] == [("m", "3"), ("s", "3"), ("motiv", "3")]


def test_failed_job_is_reported_with_its_overrides(slurm_env, tmp_path):
    """A NaN in one job of three: one line naming that job's folder (its overrides), exit 3."""
    folder = tmp_path / "sweep"
    args = ["predictor=elman", "predictor.lr=1e-3,1e30,1e-2", "predictor.warmup=0", f"steps={STEPS}"]
    result = sweep(args, folder, slurm_env)
    assert result.returncode == 3, result.stderr
    lines = result.stderr.splitlines()
    bad = folder / f"1_predictor.lr=1e+30,predictor.warmup=0,predictor=elman,steps={STEPS}"
    assert len(lines) == 1 and "non-finite" in lines[0] and str(bad) in lines[0], result.stderr
    first, failed, last = job_folders(folder)
    assert failed == bad  # its steps before the NaN are kept, marked failed
    assert json.loads((bad / "metrics.json").read_text())["status"] == "failed"
    for job in (first, last):
        check_run_folder(job, agents=1, steps=STEPS)


def test_cluster_script_is_idempotent_and_ends_what_it_started(tmp_path):
    needs(DAEMONS)
    needs_root()
    folder = tmp_path / "cluster"
    first = cluster_script("start", folder)
    assert first.returncode == 0, first.stderr
    assert first.stdout == f"export SLURM_CONF={folder}/slurm.conf\n"
    pids = dict(line.split() for line in (folder / "pids").read_text().splitlines())
    try:
        assert sorted(pids) == sorted(DAEMONS) and all(alive(pid) for pid in pids.values())
        again = cluster_script("start", folder)  # already running: the same daemons
        assert again.returncode == 0 and "already running" in again.stderr, again.stderr
        assert dict(line.split() for line in (folder / "pids").read_text().splitlines()) == pids
    finally:
        stopped = cluster_script("stop", folder)
    assert stopped.returncode == 0, stopped.stderr
    assert not any(alive(pid) for pid in pids.values()) and not (folder / "pids").exists()
    twice = cluster_script("stop", folder)
    assert twice.returncode == 0 and "nothing to stop" in twice.stderr


def alive(pid: str) -> bool:
    """Whether process ``pid`` runs (a zombie, ended but not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"
