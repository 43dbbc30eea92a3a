"""Fault injection, as a user meets faults: the app in a subprocess is killed (SIGKILL) or stopped
(SIGINT, SIGTERM); run through cli.main here (the console script's function) it loses its
folder's write access (in a subprocess too, in the slow run), meets a NaN, is pointed at a
folder already in use, or asked for more memory than there is. No computed step is ever lost, a resumed run
is bit-identical to an uninterrupted one, and every refusal is one line.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from selfdev_torch import checkpoint, cli, sizes
from selfdev_torch.outputs import Recorder, RowStore
from selfdev_torch.run import build, run
from selfdev_torch.types import TRAJECTORY_KEYS

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
APP = [sys.executable, "-m", "selfdev_torch"]
STEPS, EVERY = 200, 20  # long enough that a kill lands between the first checkpoint and the end
SMALL = ["agents=2", "log.flush_every=10"]

# each predictor (a small one) and the camera environment: the overrides of a killed run
KILLED = {
    "prototype": ["predictor=prototype"],
    "elman": ["predictor=elman", "predictor.bptt=3"],
    "elman, fast step": ["predictor=elman", "predictor.hidden=6"],  # fast/neural.py
    "gru": ["predictor=gru", "predictor.hidden=6"],
    "lstm": ["predictor=lstm", "predictor.hidden=6"],
    "mlp": ["predictor=mlp", "predictor.optimizer={_target_:torch.optim.Adam,_partial_:true,lr:0.01}"],
    "rls": ["predictor=rls"],
    "ensemble": ["predictor=ensemble", "predictor.members=2", "predictor.member.hidden=4"],
    "light_scene": ["env=light_scene", "actuation=random", "actuation.candidates=9"],
    # IAC's regions split within the run, the distractor's stream is the environment's
    "noisy_tv": [
        "env=noisy_tv",
        "motivation=learning_progress",
        "motivation.learning_progress.split_threshold=40",
    ],
}


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    pipe = subprocess.PIPE
    return subprocess.Popen([*APP, *args], cwd=cwd, env=ENV, stdout=pipe, stderr=pipe, text=True)


def stop_at_checkpoint(process: subprocess.Popen, folder: Path, signum: int) -> tuple[str, str]:
    """Sends ``signum`` as soon as the run's first checkpoint is on disk; returns its output."""
    deadline = time.monotonic() + 120
    while not checkpoint.exists(folder) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    process.send_signal(signum)
    return process.communicate(timeout=120)


def trajectory(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def uninterrupted(overrides: list[str], folder: Path, steps: int = STEPS) -> dict[str, np.ndarray]:
    """The same run, in this process, never interrupted."""
    run(cli.compose_config([*overrides, *SMALL, f"steps={steps}", f"checkpoint.every={EVERY}"]), folder)
    return trajectory(folder / "trajectory.npz")


def assert_identical(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(want)
    for key in want:
        assert got[key].shape == want[key].shape, key
        assert np.array_equal(got[key], want[key]), key  # bit for bit


def single_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].strip(), stderr
    return lines[0]


def kill_at_checkpoint(overrides: list[str], folder: Path) -> None:
    args = [*overrides, *SMALL, f"steps={STEPS}", f"checkpoint.every={EVERY}", f"hydra.run.dir={folder}"]
    process = start(args, folder.parent)
    stop_at_checkpoint(process, folder, signal.SIGKILL)
    assert process.returncode == -signal.SIGKILL, process.stderr


SLOW = pytest.mark.slow  # the predictors whose state the default run's do not already cover
KILL_CASES = [n if n in ("prototype", "light_scene") else pytest.param(n, marks=SLOW) for n in KILLED]


@pytest.mark.parametrize("name", KILL_CASES)
def test_sigkill_then_resume_is_bit_identical(name, tmp_path, capsys):
    folder = tmp_path / "run"
    kill_at_checkpoint(KILLED[name], folder)
    assert not (folder / "trajectory.npz").exists()  # killed: nothing was finished
    done = checkpoint.steps_done(folder)
    assert EVERY <= done < STEPS
    cli.main([f"resume={folder}"])
    metrics = json.loads((folder / "metrics.json").read_text())
    assert (metrics["status"], metrics["steps_done"]) == ("complete", STEPS)
    assert f"outputs: {folder}" in capsys.readouterr().out
    assert_identical(trajectory(folder / "trajectory.npz"), uninterrupted(KILLED[name], tmp_path / "ref"))


@pytest.mark.parametrize(
    ("signum", "status"),
    [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=SLOW)],  # the same path, another code
)
def test_signal_saves_the_steps_done_and_resumes(signum, status, tmp_path, capsys):
    folder = tmp_path / "run"
    args = [*SMALL, f"steps={STEPS}", f"checkpoint.every={EVERY}", f"hydra.run.dir={folder}"]
    process = start(args, tmp_path)
    _, stderr = stop_at_checkpoint(process, folder, signum)
    assert process.returncode == status, stderr
    line = single_line(stderr)
    assert f"resume={folder}" in line and signal.Signals(signum).name in line
    metrics = json.loads((folder / "metrics.json").read_text())
    done = metrics["steps_done"]
    assert metrics["status"] == "interrupted" and EVERY <= done < STEPS
    assert checkpoint.steps_done(folder) == done  # the checkpoint is of the last step saved
    saved = trajectory(folder / "trajectory.npz")
    assert all(array.shape == (2, done) for array in saved.values())
    reference = uninterrupted([], tmp_path / "ref")
    assert_identical(saved, {key: array[:, :done] for key, array in reference.items()})
    cli.main([f"resume={folder}"])
    capsys.readouterr()
    assert_identical(trajectory(folder / "trajectory.npz"), reference)


def test_resume_extends_a_complete_run(tmp_path, capsys):
    folder = tmp_path / "0_seed=0,steps=60"  # named as a sweep's job: resume= takes it as it is
    cli.main([*SMALL, "steps=60", f"checkpoint.every={EVERY}", f"hydra.run.dir='{folder}'"])
    with pytest.raises(SystemExit) as exit_:  # complete: nothing to do without steps=
        cli.main([f"resume={folder}"])
    assert exit_.value.code == 2 and "steps=N with N > 60" in capsys.readouterr().err
    cli.main([f"resume={folder}", "steps=100", f"hydra.run.dir='{folder}'"])
    assert_identical(trajectory(folder / "trajectory.npz"), uninterrupted([], tmp_path / "ref", steps=100))
    with pytest.raises(SystemExit) as exit_:  # the run keeps its own config
        cli.main([f"resume={folder}", "predictor=elman"])
    assert exit_.value.code == 2 and "predictor" in capsys.readouterr().err


def test_resume_refuses_rows_that_miss_steps(tmp_path, capsys):
    folder = tmp_path / "run"
    cli.main([*SMALL, "steps=60", f"hydra.run.dir={folder}"])
    (folder / "rows" / f"{20:012d}.npy").unlink()  # e.g. lost in a system crash
    with pytest.raises(SystemExit) as exit_:
        cli.main([f"resume={folder}", "steps=80"])
    assert exit_.value.code == 2
    line = single_line(capsys.readouterr().err)
    assert "lacks the rows of steps 20 to 29" in line and "cannot be resumed" in line


# the folder stops being writable after the third chunk of rows (os.replace is how every
# output file lands, so failing it is what a read-only or full disk does to the run)
UNWRITABLE = """
import os, sys
from selfdev_torch import cli
folder, once, real, count = sys.argv[1], sys.argv[2] == "once", os.replace, [0]
def replace(src, dst, *args, **kwargs):
    if str(dst).startswith(folder):
        count[0] += 1
        if count[0] == 4 or count[0] > 4 and not once:
            raise PermissionError(13, "Permission denied", str(dst))
    return real(src, dst, *args, **kwargs)
os.replace = replace
cli.main(sys.argv[3:])
"""


def test_unwritable_folder_during_the_run_rescues_the_steps(tmp_path, app_here, monkeypatch):
    """In this process, with UNWRITABLE's os.replace (its "always"); the slow test below runs the
    app in a subprocess with it."""
    folder, real, count = tmp_path / "run", os.replace, [0]

    def replace(src, dst, *args, **kwargs):
        if str(dst).startswith(str(folder)):
            count[0] += 1
            if count[0] >= 4:
                raise PermissionError(13, "Permission denied", str(dst))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    result = app_here([*SMALL, "steps=100", "checkpoint.every=0", f"hydra.run.dir={folder}"], tmp_path)
    monkeypatch.setattr(os, "replace", real)
    assert result.returncode == cli.EXIT_OUTPUT, result.stderr
    line = single_line(result.stderr)
    assert f"cannot write {folder}" in line and "Permission denied" in line
    rescue = Path(line.rsplit(" saved in ", 1)[1])
    saved = trajectory(rescue / "trajectory.npz")
    assert json.loads((rescue / "metrics.json").read_text())["steps_done"] == 40  # 3 chunks + the failed 4th
    reference = uninterrupted([], tmp_path / "ref", steps=100)
    assert_identical(saved, {key: array[:, :40] for key, array in reference.items()})


def test_nan_mid_run_keeps_every_agents_steps_before_it(tmp_path, app_here):
    folder = tmp_path / "run"
    plain = ["predictor.standardise=false", "predictor.replay=0", "predictor.warmup=0"]  # the paper's
    sgd = "predictor.optimizer={_target_:torch.optim.SGD,_partial_:true,lr:3}"  # training, diverging
    args = ["predictor=elman", *plain, sgd, "steps=300", *SMALL, f"hydra.run.dir={folder}"]
    result = app_here(args, tmp_path)
    assert result.returncode == cli.EXIT_NONFINITE, result.stderr
    line = single_line(result.stderr)
    step = int(line.split(" at step ")[1].split(",")[0])
    assert 10 < step < 300 and "agent " in line and "error_m" in line
    metrics = json.loads((folder / "metrics.json").read_text())
    assert (metrics["status"], metrics["steps_done"]) == ("failed", step)
    saved = trajectory(folder / "trajectory.npz")
    assert all(array.shape == (2, step) and np.isfinite(array).all() for array in saved.values())
    events = EventAccumulator(str(folder / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    assert [e.step for e in events.Scalars("reward/total")] == list(range(step))  # flushed up to it


def test_folder_in_use_is_refused_and_untouched(tmp_path, capsys):
    folder = tmp_path / "run"
    cli.main(["steps=5", f"hydra.run.dir={folder}"])
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.rglob("*") if p.is_file()}
    with pytest.raises(SystemExit) as exit_:
        cli.main(["steps=7", f"hydra.run.dir={folder}"])
    assert exit_.value.code == cli.EXIT_CONFIG
    line = single_line(capsys.readouterr().err)
    assert "already holds a run" in line and "overwrite=true" in line and f"resume={folder}" in line
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.rglob("*") if p.is_file()} == before
    cli.main(["steps=7", "overwrite=true", f"hydra.run.dir={folder}"])
    assert json.loads((folder / "metrics.json").read_text())["steps"] == 7
    assert len(list((folder / "tb").glob("events.out.tfevents.*"))) == 1  # the old run wholly gone


def test_run_ends_with_a_summary_and_a_latest_link(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cli.main(["steps=5"])
    cli.main(["steps=5"])  # most likely in the same second: a folder of its own all the same
    lines = capsys.readouterr().out.splitlines()[-5:]
    folder = Path(lines[3].removeprefix("outputs: "))
    assert lines[0].startswith("motivation") and " P " in lines[0] and " F " in lines[0]
    assert lines[1].startswith("prediction errors") and " motiv " in lines[1]
    assert "agent-steps/s" in lines[2]
    assert lines[4] == f"tensorboard: tensorboard --logdir {folder / 'tb'}"
    runs = sorted(p for p in (tmp_path / "outputs" / "default").iterdir() if not p.is_symlink())
    assert len(runs) == 2 and folder in runs
    assert (tmp_path / "outputs" / "default" / "latest").resolve() == folder.resolve()


@SLOW
def test_a_write_that_fails_once_stops_the_run_with_every_step_in_its_folder(tmp_path):
    folder = tmp_path / "run"
    args = [str(folder), "once", *SMALL, "steps=100", "checkpoint.every=0", f"hydra.run.dir={folder}"]
    result = subprocess.run(
        [sys.executable, "-c", UNWRITABLE, *args], cwd=tmp_path, env=ENV, capture_output=True, text=True
    )
    assert result.returncode == cli.EXIT_OUTPUT, result.stderr
    assert f"cannot write {folder}" in single_line(result.stderr)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert (metrics["status"], metrics["steps_done"]) == ("failed", 40)  # the failed chunk's rows too
    reference = uninterrupted([], tmp_path / "ref", steps=100)
    saved = trajectory(folder / "trajectory.npz")
    assert_identical(saved, {key: array[:, :40] for key, array in reference.items()})


# --- the preflight: sizes and bad values, in this process (the app calls the same functions)


def refusal(capsys, overrides: list[str], multirun: bool = False) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.preflight(overrides, multirun)
        cli.prepare_folder(overrides, multirun)
    assert exit_.value.code == cli.EXIT_CONFIG
    return single_line(capsys.readouterr().err)


BAD = {  # a command line → what its one line must say
    "agents=1000000000": "agents, actuation.candidates: the run needs about",
    "predictor.capacity=100000000000": "agents, predictor: the run needs about",
    "steps=1000000000000": "steps, agents: the outputs need about",
    "seed=99999999999999999999": "seed: must be an integer in [0, 9223372036854775807]",
    "seed=9223372036854775807 agents=2": "seed: must be an integer in [0, 9223372036854775806]",
    "+predictor.foo=1": "predictor.foo: no such argument; allowed: capacity, k",
    "predictor=elman predictor.optimizer={_target_:torch.optim.Adam,_partial_:true,lrr:0.01}": "lrr: no such",
    "predictor=elman predictor.optimizer={_target_:torch.optim.Adam,_partial_:true,lr:-1}": "rate: -1",
    "predictor=ensemble +predictor.member.optimizer={_target_:torch.optim.Adam,_partial_:true,betas:3}": (
        "predictor.member.optimizer: Adam rejects"
    ),
    "actuation.tie_tolerance=inf": "must be a finite number >= 0.0, got inf",
    "seed=0,1": "seed: a comma list is a sweep; run it with -m: selfdev-run -m seed=0,1",
    "overwrite=maybe": "overwrite: must be true or false",
}


@pytest.mark.parametrize("case", BAD)
def test_bad_value_is_one_line(case, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    start = time.monotonic()
    assert BAD[case] in refusal(capsys, case.split())
    assert time.monotonic() - start < 20  # refused before allocating, not after
    assert not list(tmp_path.iterdir())


def test_unwritable_output_folder_is_one_line(capsys, tmp_path):
    (tmp_path / "file").touch()
    assert "is not a folder" in refusal(capsys, [f"hydra.run.dir={tmp_path / 'file' / 'run'}"])
    if os.geteuid() != 0:  # root writes anywhere
        (tmp_path / "locked").mkdir(mode=0o500)
        assert "permission denied" in refusal(capsys, [f"hydra.run.dir={tmp_path / 'locked' / 'run'}"])


def test_multirun_checks_every_combination_before_any_job(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep = ["env.pan_limits=[-90,90],[-10,10]", "env.initial_head=[0,0],[50,0]"]
    assert len(cli.sweep_jobs(sweep)) == 4
    line = refusal(capsys, sweep, multirun=True)  # each value is fine alone; one pair is not
    assert line.startswith("selfdev-run: error: job env.pan_limits=[-10,10] env.initial_head=[50,0]: ")
    assert "initial_head[0]" in line and not list(tmp_path.iterdir())


def test_streaming_holds_no_steps_in_memory(tmp_path):
    """With a store, a billion-step recorder is its flush buffer alone; the rows go to disk
    and trajectory.npz, assembled from them, reads as np.savez's file of the same arrays."""
    keys = ("a", "b")
    recorder = Recorder(3, 10**9, torch.device("cpu"), 4, keys=keys, store=RowStore(tmp_path, keys))
    assert recorder.arrays is None and recorder._buffer.shape == (4, 2, 3)
    rows = torch.arange(2 * 3 * 10, dtype=torch.float32).reshape(10, 2, 3)
    for row in rows:
        recorder.record({"a": row[0], "b": row[1]})
    recorder.flush()
    assert [start for start, _ in recorder.store.chunks()] == [0, 4, 8]
    recorder.store.write_trajectory(tmp_path / "trajectory.npz", 10)
    want = {"a": rows[:, 0].T.numpy(), "b": rows[:, 1].T.numpy()}  # (A, steps)
    assert_identical(trajectory(tmp_path / "trajectory.npz"), want)


def test_preflight_builds_one_agent_not_the_population(monkeypatch, capsys):
    import selfdev_torch.run as runner

    built = []
    real = runner.build
    monkeypatch.setattr(runner, "build", lambda cfg: built.append(cfg.agents) or real(cfg))
    cli.preflight(["agents=5000", "steps=10"], multirun=False)
    assert built == [1]


def test_flush_every_is_capped_at_steps(tmp_path):
    recorder = Recorder(2, 10, torch.device("cpu"), 10**8)  # would be 7 GB of buffer
    assert recorder._buffer.shape == (10, len(TRAJECTORY_KEYS), 2)
    cli.main(["steps=10", "log.flush_every=100000000", f"hydra.run.dir={tmp_path / 'run'}"])
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["steps_done"] == 10


@pytest.mark.parametrize("predictor", ["prototype", "elman", "lstm", "mlp", "rls", "ensemble"])
def test_size_estimate_matches_the_predictors_built(predictor, make_cfg):
    """The estimate (from the config alone) against the bytes of the tensors actually built."""
    cfg = make_cfg(f"predictor={predictor}", agents=3)
    agent, _, _ = build(cfg)
    built = sum(_bytes(p.state_dict()) for p in agent.predictors)
    estimated = sizes.estimate(cfg)["predictors"]
    assert built / 2.5 <= estimated <= built * 2.5, (built, estimated)


def _bytes(state) -> int:
    if isinstance(state, torch.Tensor):
        return state.numel() * state.element_size()
    if isinstance(state, dict):
        return sum(_bytes(v) for v in state.values())
    if isinstance(state, list | tuple):
        return sum(_bytes(v) for v in state)
    return 0
