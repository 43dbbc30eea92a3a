"""The app end to end: every config option builds, every preset runs and writes the outputs of
docs/architecture.md ("Outputs"), runs are reproducible, a population equals its agents run alone, and the
command line answers mistakes with one line and no files ("Errors and bad input"; NaNs:
test_faults.py).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import hydra
import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from selfdev_torch import outputs
from selfdev_torch.run import build, run
from selfdev_torch.types import TRAJECTORY_KEYS

CONF = Path(__file__).resolve().parent.parent / "conf"
GROUPS = ("env", "predictor", "motivation", "actuation", "experiment")
DEVICES = ("m", "s", "motiv")
TB_TAGS = (
    "motivation/P",
    "motivation/F",
    "motivation/sigma_idpan",
    "reward/total",
    "head/pan",
    "head/tilt",
    "light/pan",
    "light/tilt",
    "error/m",
    "error/s",
    "error/motiv",
)
# the subprocesses: one intra-op thread (tiny tensors; extra threads only contend on 2 cores)
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def options(group: str) -> list[str]:
    return sorted(path.stem for path in (CONF / group).glob("*.yaml"))


OPTIONS = [(group, option) for group in GROUPS for option in options(group)]


pytestmark = pytest.mark.usefixtures("one_thread_module")


def load_trajectory(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def run_to(folder: Path, cfg) -> dict[str, np.ndarray]:
    """Runs ``cfg`` into ``folder`` and returns its trajectory."""
    run(cfg, folder)
    return load_trajectory(folder / "trajectory.npz")


# --- every option of every group composes and builds ---------------------------------------


def test_every_group_has_options():
    assert all(options(group) for group in GROUPS), OPTIONS


NEEDS = {"motivation=disagreement": ["predictor@predictors.s=ensemble"]}  # an ensemble's spread


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_option_builds(group, option, make_cfg):
    cfg = make_cfg(f"{group}={option}", *NEEDS.get(f"{group}={option}", []))
    agent, env, device = build(cfg)
    assert agent.agents == cfg.agents
    assert device == torch.device("cpu")


PREDICTORS = [(device, option) for device in DEVICES for option in options("predictor")]


@pytest.mark.parametrize(("device", "option"), PREDICTORS, ids=[f"{d}={o}" for d, o in PREDICTORS])
def test_predictor_for_one_device_builds(device, option, make_cfg):
    cfg = make_cfg(f"predictor@predictors.{device}={option}")
    agent, _, _ = build(cfg)
    own = hydra.utils.get_class(cfg.predictors[device]._target_)
    shared = hydra.utils.get_class(cfg.predictor._target_)
    assert type(getattr(agent.predictors, device)) is own
    assert all(type(getattr(agent.predictors, d)) is shared for d in DEVICES if d != device)


# --- every preset runs and writes the outputs --------------------------------------------


def check_trajectory(path: Path, agents: int, steps: int) -> dict[str, np.ndarray]:
    trajectory = load_trajectory(path)
    assert sorted(trajectory) == sorted(TRAJECTORY_KEYS)
    for key, array in trajectory.items():
        assert array.dtype == np.float32, key
        assert array.shape == (agents, steps), key
    return trajectory


def check_metrics(path: Path, trajectory: dict[str, np.ndarray], agents: int, steps: int) -> None:
    metrics = json.loads(path.read_text())
    assert metrics["steps"] == steps and metrics["agents"] == agents
    assert metrics["wall_s"] > 0 and metrics["agent_steps_per_s"] > 0
    assert sorted(metrics["final"]) == sorted(TRAJECTORY_KEYS)
    tail = max(1, steps // 10)
    for key in TRAJECTORY_KEYS:
        expected = float(trajectory[key][:, -tail:].mean())
        assert metrics["final"][key] == pytest.approx(expected, rel=1e-6, abs=1e-9), key


def check_tensorboard(folder: Path, steps: int, trajectory: dict | None = None) -> None:
    """Every tag at every step; with ``trajectory``, each scalar is its agents' mean that step."""
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0, "tensors": 0})
    events.Reload()
    tags = events.Tags()
    assert set(TB_TAGS) <= set(tags["scalars"])
    assert [e.step for e in events.Scalars("reward/total")] == list(range(steps))
    for key in TRAJECTORY_KEYS if trajectory is not None else ():
        written = [e.value for e in events.Scalars(outputs.TB_TAGS[key])]
        assert written == pytest.approx(trajectory[key].mean(0).tolist(), rel=1e-6, abs=1e-9), key
    text = [name for name in tags["tensors"] if name.startswith("config")]
    assert text, tags["tensors"]
    config = events.Tensors(text[0])[0]
    assert config.step == 0
    assert b"steps: " in config.tensor_proto.string_val[0]


def test_event_checksums_are_tensorboards():
    """The event records' checksums (outputs.masked_crc32c, by google-crc32c) are TensorBoard's
    own Python ones at every length, and the CRC-32C is the standard one (its check value)."""
    import google_crc32c
    from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c as python_crc

    from selfdev_torch.outputs import masked_crc32c

    generator = np.random.default_rng(0)
    lengths = [0, 1, 8, 63, 64, 65, 425, 2047, 2048, 2049, 3000]
    for n in lengths:
        for data in (generator.integers(0, 256, n, dtype=np.uint8).tobytes(), b"\xff" * n, bytes(n)):
            assert masked_crc32c(data) == python_crc(data), n
    assert google_crc32c.value(b"123456789") == 0xE3069283
    one, other = b"123456789" * 8, b"123456789" * 7 + b"x"
    assert masked_crc32c(one) == python_crc(one) != masked_crc32c(other)  # it reads the bytes


@pytest.mark.parametrize("preset", options("experiment"))
def test_experiment_runs_and_writes_outputs(preset, tmp_path, make_cfg):
    agents, steps = 2, 20
    metrics = run(make_cfg(f"experiment={preset}", steps=steps, agents=agents), tmp_path)
    assert metrics["steps"] == steps
    trajectory = check_trajectory(tmp_path / "trajectory.npz", agents, steps)
    check_metrics(tmp_path / "metrics.json", trajectory, agents, steps)
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    check_tensorboard(tmp_path / "tb", steps, trajectory)


# --- reproducibility and independence of agents ------------------------------------------


@pytest.mark.parametrize("predictor", ["prototype", "elman"])
def test_same_seed_same_trajectory(predictor, tmp_path, make_cfg):
    overrides = (f"predictor={predictor}", "seed=3")
    first = run_to(tmp_path / "a", make_cfg(*overrides, steps=40))
    second = run_to(tmp_path / "b", make_cfg(*overrides, steps=40))
    for key in TRAJECTORY_KEYS:
        assert np.array_equal(first[key], second[key]), key


# the Elman with its replay and warm-up on, lighter than the defaults to keep the test short
ELMAN = "predictor=elman predictor.replay_updates=2 predictor.replay_batch=8 predictor.warmup=50"


# the Elman's run (9 s) is slow-marked: test_predictor_contract holds it to the rule in the default run
@pytest.mark.parametrize(
    "override",
    ["predictor=prototype", pytest.param(ELMAN, marks=pytest.mark.slow), "actuation=random", "actuation=cem"],
)
def test_population_equals_agents_alone(override, tmp_path, make_cfg):
    # CEM's step is the dearest (48 anticipations in 3 refits): 60 steps (4.5 s -> 1.5 s), enough
    # that a coupling of the agents' truncation near a limit shows
    seed, steps, overrides = 7, 60 if override == "actuation=cem" else 200, override.split()
    population = run_to(tmp_path / "all", make_cfg(*overrides, f"seed={seed}", steps=steps, agents=3))
    for i in range(3):
        alone = run_to(tmp_path / f"{i}", make_cfg(*overrides, f"seed={seed + i}", steps=steps, agents=1))
        for key in TRAJECTORY_KEYS:
            np.testing.assert_allclose(population[key][i], alone[key][0], rtol=0, atol=1e-5, err_msg=key)


# --- the app in a subprocess -------------------------------------------------------------


def console_script() -> str:
    beside = Path(sys.executable).parent / "selfdev-run"
    return str(beside) if beside.exists() else shutil.which("selfdev-run") or "selfdev-run"


APPS = {"module": [sys.executable, "-m", "selfdev_torch"], "script": [console_script()]}


def app(args: list[str], cwd: Path, how: str = "module") -> subprocess.CompletedProcess:
    command = [*APPS[how], *args]
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=120)


# each entry point starts once in the default run (a run through one, --help through the other);
# the other pairing, which starts the same two entry points again, in the slow run
@pytest.mark.parametrize("how", ["module", pytest.param("script", marks=pytest.mark.slow)])
def test_app_runs(how, tmp_path):
    result = app(["steps=5", "agents=2", f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, how)
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "run"
    for name in ("trajectory.npz", "metrics.json", ".hydra/config.yaml"):
        assert (folder / name).is_file(), name
    assert list((folder / "tb").glob("events.out.tfevents.*"))
    check_trajectory(folder / "trajectory.npz", agents=2, steps=5)
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


@pytest.mark.parametrize("how", ["script", pytest.param("module", marks=pytest.mark.slow)])
def test_app_help(how, tmp_path):
    result = app(["--help"], tmp_path, how)
    assert result.returncode == 0, result.stderr
    assert "predictor" in result.stdout and "experiment" in result.stdout
    assert not list(tmp_path.iterdir())


# each bad command line → the key its error line must name. One of each kind of error runs in
# the default run, the first in a subprocess (the exit status and stderr a user meets), the others
# through cli.main here (the console script's own function; a subprocess is ~3 s of importing
# torch); the rest in the slow run, in subprocesses.
BAD = {
    "foo=1": "foo",
    "predictor=nope": "predictor",
    "steps=abc": "steps",
    "device=cuda": "device",
    "actuation=cem actuation.elites=17": "actuation.elites",
    "-m steps=5,-1": "steps",
}
BAD_SLOW = {
    "steps=-5": "steps",
    "agents=0": "agents",
    "motivation.stability_window=0": "motivation.stability_window",
    "motivation.familiarity_window=0": "motivation.familiarity_window",
    "motivation.reward.alpha=[1,2]": "motivation.reward.alpha",
    "actuation.candidates=24": "actuation.candidates",
    "actuation.horizon=0": "actuation.horizon",
}
HAS_CUDA = torch.cuda.is_available()
NO_CUDA = pytest.mark.skipif(HAS_CUDA, reason="CUDA is available here, so device=cuda is a valid value")


def bad_runs(cases: dict[str, str], tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """Every bad command line, run side by side, each from an empty folder of its own."""
    runnable = [case for case in cases if not (case == "device=cuda" and HAS_CUDA)]
    folders = {case: tmp_path_factory.mktemp("bad") for case in runnable}
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        results = pool.map(lambda case: app(case.split(), folders[case]), runnable)
        return {case: (result, folders[case]) for case, result in zip(runnable, results, strict=True)}


@pytest.fixture(scope="module")
def bad_slow(tmp_path_factory):
    return bad_runs(BAD_SLOW, tmp_path_factory)


def check_refused(result: subprocess.CompletedProcess, cwd: Path, key: str) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].strip(), result.stderr
    assert key in lines[0]
    assert not list(cwd.iterdir())


@pytest.mark.parametrize("case", [pytest.param(c, marks=NO_CUDA) if c == "device=cuda" else c for c in BAD])
def test_bad_input_is_one_line_and_no_files(case, tmp_path, app_here):
    result = (app if case == next(iter(BAD)) else app_here)(case.split(), tmp_path)
    check_refused(result, tmp_path, BAD[case])


@pytest.mark.slow
@pytest.mark.parametrize("case", BAD_SLOW)
def test_more_bad_input_is_one_line_and_no_files(case, bad_slow):
    check_refused(*bad_slow[case], BAD_SLOW[case])
