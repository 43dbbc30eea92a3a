"""Sweeps: `selfdev-run -m` on Hydra's basic, joblib and submitit_local launchers writes one
complete run folder per job, each run logs its config and final metrics for TensorBoard's
HPARAMS tab, the SLURM launcher composes, and the preflight checks launcher settings.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.hparams import metadata as hparams_metadata

from selfdev_torch import cli
from selfdev_torch.outputs import flat_config
from selfdev_torch.run import run
from selfdev_torch.types import TRAJECTORY_KEYS

# the subprocesses: one intra-op thread (tiny tensors; extra threads only contend on 2 cores)
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
STEPS = 5


def app(args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "selfdev_torch", *args]
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout)


def read_hparams(tb: Path) -> tuple[dict, list[str], EventAccumulator]:
    """The hparams of a run's event folder, its metric names, and the folder's events."""
    events = EventAccumulator(str(tb), size_guidance={"scalars": 0, "tensors": 0})
    events.Reload()
    content = events.PluginTagToContent(hparams_metadata.PLUGIN_NAME)
    start = hparams_metadata.parse_session_start_info_plugin_data(
        content[hparams_metadata.SESSION_START_INFO_TAG]
    )
    experiment = hparams_metadata.parse_experiment_plugin_data(content[hparams_metadata.EXPERIMENT_TAG])
    hparams = {name: getattr(value, value.WhichOneof("kind")) for name, value in start.hparams.items()}
    return hparams, [info.name.tag for info in experiment.metric_infos], events


def check_run_folder(folder: Path, agents: int, steps: int, hydra: bool = True) -> dict:
    """A complete run folder (docs/architecture.md, "Outputs") whose events hold its hparams; returns
    the hparams."""
    with np.load(folder / "trajectory.npz") as data:
        assert set(TRAJECTORY_KEYS) <= set(data.files)
        assert all(data[key].shape == (agents, steps) for key in data.files)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["steps"] == steps and metrics["agents"] == agents
    if hydra:
        assert {p.name for p in (folder / ".hydra").iterdir()} >= {"config.yaml", "overrides.yaml"}
    tb = folder / "tb"
    assert len(list(tb.glob("events.out.tfevents.*"))) == 1  # one run, one row of HPARAMS
    hparams, metric_names, events = read_hparams(tb)
    assert hparams["agents"] == agents and hparams["steps"] == steps
    assert {"final/P", "final/error_s", "agent_steps_per_s"} <= set(metric_names)
    final_p = events.Scalars("final/P")
    assert [e.step for e in final_p] == [steps]
    assert final_p[0].value == pytest.approx(metrics["final"]["P"], rel=1e-6)
    return hparams


# --- a 2-job multirun on each local launcher ---------------------------------------------


# joblib and submitit_local (6 s each, more under load) in the slow run
@pytest.mark.parametrize(
    "launcher",
    ["basic", *(pytest.param(launcher, marks=pytest.mark.slow) for launcher in ("joblib", "submitit_local"))],
)
def test_multirun_writes_complete_run_folders(launcher, tmp_path, app_here):
    sweep = tmp_path / "sweep"
    args = ["-m", "seed=0,1", f"steps={STEPS}", "agents=1", f"hydra/launcher={launcher}"]
    result = (app if launcher != "basic" else app_here)([*args, f"hydra.sweep.dir={sweep}"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert f"sweep outputs: {sweep}" in result.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["sweep"]  # nothing written beside it
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert jobs == [f"{i}_agents=1,seed={i},steps={STEPS}" for i in (0, 1)]  # no hydra/... in them
    for i, job in enumerate(jobs):
        hparams = check_run_folder(sweep / job, agents=1, steps=STEPS)
        assert hparams["seed"] == i


@pytest.mark.parametrize("launcher", ["basic", pytest.param("joblib", marks=pytest.mark.slow)])
def test_failed_job_lets_the_others_run(launcher, tmp_path, app_here):
    """A NaN in one job (with joblib, in another process): one line, exit status 3."""
    sweep = tmp_path / "sweep"
    args = ["-m", "predictor=elman", "predictor.lr=1e30,1e-3", "predictor.warmup=0", f"steps={STEPS}"]
    args.append(f"hydra/launcher={launcher}")
    result = (app if launcher != "basic" else app_here)([*args, f"hydra.sweep.dir={sweep}"], tmp_path)
    assert result.returncode == 3, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "non-finite" in lines[0] and "step" in lines[0], result.stderr
    failed, good = sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert "job predictor=elman predictor.lr=1e+30" in lines[0] and str(failed) in lines[0]
    assert json.loads((failed / "metrics.json").read_text())["status"] == "failed"
    check_run_folder(good, agents=1, steps=STEPS)


# --- hparams of a single run --------------------------------------------------------------


def test_run_logs_flat_config_as_hparams(tmp_path, make_cfg):
    cfg = make_cfg("predictor.k=2", steps=10, agents=2)
    run(cfg, tmp_path)
    hparams = check_run_folder(tmp_path, agents=2, steps=10, hydra=False)
    assert hparams["predictor.k"] == 2
    assert hparams["motivation.reward.alpha"] == str(list(cfg.motivation.reward.alpha))
    assert set(hparams) == set(flat_config(cfg))


def test_flat_config():
    cfg = OmegaConf.create({"a": {"b": 1, "c": [1, 2], "d": None}, "e": "x", "f": True, "g": "${a.b}"})
    assert flat_config(cfg) == {"a.b": 1, "a.c": "[1, 2]", "e": "x", "f": True, "g": 1}


# --- SLURM and the preflight's launcher checks -----------------------------------------


SLURM = [
    "hydra/launcher=submitit_slurm",
    "hydra.launcher.partition=gpu",
    "hydra.launcher.timeout_min=90",
    "hydra.launcher.cpus_per_task=4",
]


def test_slurm_launcher_composes(tmp_path, app_here):
    result = app_here([*SLURM, "--cfg", "hydra", "--package", "hydra.launcher"], tmp_path)
    assert result.returncode == 0, result.stderr
    for line in ("partition: gpu", "timeout_min: 90", "cpus_per_task: 4", "SlurmLauncher"):
        assert line in result.stdout, result.stdout
    assert not list(tmp_path.iterdir())


LAUNCHER_OK = [
    ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
    ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5", "hydra.launcher.cpus_per_task=1"],
]


@pytest.mark.parametrize("overrides", LAUNCHER_OK, ids=["joblib", "submitit_local"])
def test_preflight_accepts_launcher_overrides(overrides):
    cli.preflight(["seed=0,1", "steps=5", *overrides], multirun=True)


def test_preflight_checks_slurm_jobs_by_name_only(monkeypatch):
    """On a login node with srun but no GPU, device=cuda is checked by name; jobs run elsewhere."""
    monkeypatch.setattr(cli.shutil, "which", lambda name: f"/usr/bin/{name}")
    cli.preflight(["seed=0,1", "steps=5", "device=cuda", *SLURM], multirun=True)
    with pytest.raises(SystemExit) as exit_:
        cli.preflight(["seed=0,1", "device=gpu", *SLURM], multirun=True)
    assert exit_.value.code == cli.EXIT_CONFIG


# each bad launcher command line → what its one error line must say
BAD_LAUNCHER = {
    "hydra/launcher=joblib hydra.launcher.n_job=2": "hydra.launcher.n_job: no such key for hydra/launcher"
    "=joblib; allowed: n_jobs",
    "hydra/launcher=joblib hydra.launcher.n_jobs=x": "hydra.launcher.n_jobs: Value 'x'",
    "hydra.launcher.n_jobs=2": "hydra/launcher=joblib",
    "hydra/launcher=nope": "allowed: basic, joblib, submitit_local, submitit_slurm",
    " ".join(SLURM): "srun not found",
}


@pytest.mark.parametrize("case", BAD_LAUNCHER)
def test_preflight_names_bad_launcher_settings(case, monkeypatch, capsys):
    monkeypatch.setattr(cli.shutil, "which", lambda name: None)  # no SLURM here
    with pytest.raises(SystemExit) as exit_:
        cli.preflight(["seed=0,1", *case.split()], multirun=True)
    assert exit_.value.code == cli.EXIT_CONFIG
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and BAD_LAUNCHER[case] in lines[0], lines


def test_submitit_local_on_cuda_needs_a_gpu_asked_for():
    local, asked = (["hydra/launcher=submitit_local"], ["hydra.launcher.gpus_per_node=1"])
    hides = cli.compose_config(local, with_hydra=True).hydra.launcher
    gives = cli.compose_config(local + asked, with_hydra=True).hydra.launcher
    cuda, cpu = OmegaConf.create({"device": "cuda"}), OmegaConf.create({"device": "cpu"})
    with pytest.raises(cli.ConfigError, match="gpus_per_node"):
        cli.check_gpus(hides, cuda)
    cli.check_gpus(gives, cuda)
    cli.check_gpus(hides, cpu)
