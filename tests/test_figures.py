"""selfdev_torch.analysis on synthetic trajectories with known answers, and scripts/plot_figures.py
end to end on a tiny budget: well-formed PNGs, measurements.json, and the figures in TensorBoard.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from selfdev_torch import experiments
from selfdev_torch.analysis import (
    Scene,
    bin_coverage,
    detail_window,
    find_maxima,
    match_maxima,
    per_agent,
    rolling_correlation,
    running_mean,
    settled_runs,
    sustained_from,
    switched_pair,
)

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "plot_figures.py"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


# --- synthetic trajectories ----------------------------------------------------------------------


def journey(
    stops: list[tuple[tuple[float, float], int]], speed: float = 3.0, jitter: float = 0.3, seed: int = 0
):
    """A world position that dwells at each ``(point, steps)`` in turn (with uniform jitter of
    ±``jitter``) and travels between them in straight lines at ``speed`` degrees per step."""
    rng = np.random.default_rng(seed)
    path: list[np.ndarray] = []
    for k, (point, steps) in enumerate(stops):
        point = np.asarray(point, dtype=float)
        if k:
            start = path[-1]
            legs = int(np.ceil(np.hypot(*(point - start)) / speed))
            path += [start + (point - start) * i / legs for i in range(1, legs)]
        path += [point + rng.uniform(-jitter, jitter, 2) for _ in range(steps)]
    array = np.array(path)
    return array[:, 0], array[:, 1]


A, B, C = (10.0, 5.0), (40.0, -8.0), (-30.0, 20.0)


def test_settled_runs_exact_indices():
    pan = np.array([0, 0, 0, 0, 5, 10, 10, 10, 10, 10, 10, 20, 20], dtype=float)
    tilt = np.zeros_like(pan)
    # steps 0-3 (4 steps) and 5-10 (6 steps) are still; 11-12 is too short for min_run=3
    assert settled_runs(pan, tilt, still=0.5, min_run=3) == [(0, 4), (5, 11)]
    assert settled_runs(pan, tilt, still=0.5, min_run=5) == [(5, 11)]
    assert settled_runs(pan, tilt, still=6.0, min_run=3) == [(0, 11)]  # the 5-degree moves count as still


def test_find_maxima_recovers_dwells_positions_and_visits():
    pan, tilt = journey([(A, 50), (B, 30), (A, 40), (C, 20)], jitter=0.3)
    found = find_maxima(pan, tilt, still=1.0, min_run=5, radius=5.0)
    assert len(found) == 3
    # sorted by dwell: A (50 + 40 steps), then B (30), then C (20); each stay counts its own steps
    np.testing.assert_allclose(found.positions, [A, B, C], atol=0.3)
    assert found.dwell.tolist() == [90, 30, 20]
    assert found.visits.tolist() == [2, 1, 1]
    assert [label for label, _, _ in found.sequence] == [0, 1, 0, 2]
    assert found.switches == 3
    # labels: the steps of each stay carry its maximum; travelling steps are unsettled
    assert (found.labels[:50] == 0).all() and (found.labels == -1).sum() > 20
    assert (found.labels >= 0).sum() == found.dwell.sum()


def test_find_maxima_ignores_short_pauses_and_merges_near_positions():
    # a 3-step pause on the way is below min_run; two stays 2 degrees apart are one maximum
    pan, tilt = journey([(A, 30), ((25.0, 0.0), 3), (B, 30), ((B[0] + 2.0, B[1]), 25)], jitter=0.2)
    found = find_maxima(pan, tilt, still=1.0, min_run=5, radius=5.0)
    assert len(found) == 2
    np.testing.assert_allclose(found.positions[0], (B[0] + 2.0 * 25 / 55, B[1]), atol=0.3)  # dwell-weighted
    assert found.dwell.tolist() == [55, 30] and found.visits.tolist() == [1, 1]  # B, B + 2: one visit
    separate = find_maxima(*journey([(A, 30), (B, 30), ((B[0] + 8.0, B[1]), 25)]), still=1.0, radius=5.0)
    assert len(separate) == 3


def test_find_maxima_without_settling_and_min_dwell():
    moving = np.arange(100, dtype=float)
    empty = find_maxima(moving, moving, still=0.5)
    assert len(empty) == 0 and empty.sequence == [] and (empty.labels == -1).all()
    pan, tilt = journey([(A, 40), (B, 8)], jitter=0.1)
    assert len(find_maxima(pan, tilt, still=1.0, min_run=5)) == 2
    assert len(find_maxima(pan, tilt, still=1.0, min_run=5, min_dwell=20)) == 1


def test_match_maxima_counts_matches_and_errors():
    found = np.array([[0.0, 0.0], [10.0, 0.5], [50.0, 50.0], [0.4, 0.0]])
    true = np.array([[0.3, 0.0], [10.0, 0.0], [30.0, 30.0]])
    match = match_maxima(found, true, tolerance=2.0)
    assert match.matched == 2
    assert match.found_index.tolist() == [3, 1, -1]  # one to one, closest pair first: (0.4, 0) is 0.1 away
    np.testing.assert_allclose(match.error[:2], [0.1, 0.5], atol=1e-9)
    assert np.isnan(match.error[2])
    assert match.spurious == [0, 2]
    summary = match.as_dict()
    assert summary["true"] == 3 and summary["matched"] == 2 and summary["spurious"] == 2
    assert summary["mean_error"] == pytest.approx(0.3)
    none = match_maxima(np.zeros((0, 2)), true)
    assert none.matched == 0 and np.isnan(none.error).all()


def test_end_to_end_synthetic_map():
    """A journey over three of four true maxima: all three found within 0.5 degrees, one missed."""
    true = np.array([A, B, C, (70.0, 30.0)])
    pan, tilt = journey([(A, 60), (B, 40), (A, 30), (B, 30), (A, 20), (C, 50)], jitter=0.4, seed=3)
    found = find_maxima(pan, tilt, still=1.0)
    match = match_maxima(found.positions, true, tolerance=5.0)
    assert match.matched == 3 and match.found_index[3] == -1
    assert np.nanmax(match.error) < 0.5
    pair, switches = switched_pair(found)
    assert pair == (0, 1) and len(switches) == 4  # A-B-A-B-A
    start, end = detail_window(found, len(pan), length=150)
    assert end - start == 150
    assert sum(start <= s < end for s in switches) == 4


def test_detail_window_without_switches_centres_the_only_stay():
    pan = np.concatenate([np.linspace(-80, 10, 31), np.full(50, 10.0), np.linspace(10, 80, 21)[1:]])
    found = find_maxima(pan, np.zeros_like(pan), still=1.0)
    assert found.sequence == [(0, 30, 80)] and found.switches == 0
    assert detail_window(found, len(pan), length=40) == (35, 75)  # centred on step 55
    assert detail_window(found, len(pan)) == (1, 101)  # default length 100: clipped to the 101 steps


# --- time series helpers ------------------------------------------------------------------------


def test_running_mean_matches_a_loop():
    x = np.random.default_rng(0).normal(size=(2, 30))
    expected = np.array([[x[a, max(0, t - 4) : t + 1].mean() for t in range(30)] for a in range(2)])
    np.testing.assert_allclose(running_mean(x, 5), expected)


def test_rolling_correlation_and_sustained_from():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(1, 40)), rng.normal(size=(1, 40))
    rolling = rolling_correlation(a, b, 10)
    assert np.isnan(rolling[0, :9]).all()
    np.testing.assert_allclose(rolling[0, 20], np.corrcoef(a[0, 11:21], b[0, 11:21])[0, 1])
    mask = np.array([[True, False, True, True], [True, True, True, True], [True, True, True, False]])
    assert sustained_from(mask).tolist() == [2, 0, -1]


def test_bin_coverage():
    assert bin_coverage(np.array([[-90.0, 90.0], [0.0, 1.0]]), -90, 90, 10).tolist() == pytest.approx(
        [2 / 18, 1 / 18]
    )


def test_claims_on_a_perfect_tracker():
    """A head that follows a sinusoidal light exactly: fig 9's claim holds; fig 8's is measurable."""
    steps = 400
    t = np.arange(steps)
    light_pan, light_tilt = 40 * np.sin(0.05 * t), 20 * np.cos(0.05 * t)
    head_pan, head_tilt = np.roll(light_pan, 1), np.roll(light_tilt, 1)
    ones = np.ones(steps)
    trajectory = {
        "P": ones,
        "h_pan": head_pan,
        "h_tilt": head_tilt,
        "light_pan": light_pan,
        "light_tilt": light_tilt,
        "i_dpan": light_pan - head_pan,
        "i_dtilt": light_tilt - head_tilt,
        "sigma_idpan": ones - np.exp(-t / 20) * 0.01,
        "sigma_idtilt": ones - np.exp(-t / 10) * 0.01,
    }
    trajectory = {k: v[None] for k, v in trajectory.items()}
    claims = {c.key: c for c in experiments.measure("light_stability", trajectory, Scene())}
    assert claims["fig09_tracks_light"].holds
    assert claims["fig08_tilt_before_pan"].holds  # tilt's time constant is half pan's
    json.dumps({k: c.as_dict() for k, c in claims.items()})  # JSON-ready


def test_per_agent_verdicts():
    """A claim applied agent by agent: fig 4's rise holds for the agent whose F rises, not the flat one."""
    steps = 400
    rising = np.concatenate([np.full(steps // 2, 0.1), np.full(steps // 2, 0.4)])
    trajectory = {"P": np.ones((2, steps)), "F": np.stack([rising, np.full(steps, 0.2)])}
    from selfdev_torch.analysis.simulation import fig04_F_rises

    assert per_agent(fig04_F_rises, trajectory, Scene()).tolist() == [True, False]
    verdicts = experiments.verdicts_per_agent(
        "familiarity", {**trajectory, "h_pan": np.zeros((2, steps))}, Scene()
    )
    assert verdicts["fig04_F_rises"].tolist() == [True, False]
    assert verdicts["fig05_covers_pan_range"].tolist() == [False, False]  # a head that never moves
    assert fig04_F_rises(trajectory, Scene()).numbers["ratio"] == pytest.approx(0.3 / 0.15)


def test_registry_matches_the_presets():
    """One entry per conf/experiment/ preset; claim keys are their functions' names and figures."""
    presets = {p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml")}
    assert set(experiments.EXPERIMENTS) == presets
    for experiment in experiments.EXPERIMENTS.values():
        for claim in experiment.claims:
            assert claim.key[:5] in experiment.figures, claim.key
    keys = list(experiments.expected_verdicts())
    assert len(keys) == len(set(keys)) == 18


# --- the script end to end ------------------------------------------------------------------------


def run_script(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), *args]
    result = subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def script_here(*args: str, capsys) -> subprocess.CompletedProcess:
    """The script's ``main(args)`` in this process (its replots import nothing new): a process's
    status and output; ``SystemExit("message")`` as Python's exit, status 1 and the message."""
    spec = importlib.util.spec_from_file_location("plot_figures", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    try:
        status = module.main(list(args))
    except SystemExit as exit_:
        status = exit_.code
    out, err = capsys.readouterr()
    if isinstance(status, str):
        status, err = 1, err + status + "\n"
    return subprocess.CompletedProcess(args, status, out, err)


def check_png(path: Path) -> None:
    from matplotlib.image import imread

    assert path.is_file(), path
    assert 5_000 < path.stat().st_size < 200_000, (path, path.stat().st_size)
    image = imread(path)
    assert image.shape[:2] == (420, 720)  # 6 x 3.5 in at 120 dpi
    assert image[..., :3].std() > 0.05  # not blank


def tensorboard_images(folder: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"images": 0})
    events.Reload()
    return set(events.Tags()["images"])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The script on 60 steps of one agent, for one simulated preset and the robot scene."""
    out = tmp_path_factory.mktemp("figures")
    args = ["--out", str(out), "--steps", "60", "--agents", "1", "--experiments", "light_stability", "aibo"]
    result = run_script(*args, cwd=out)
    return out, result


def test_script_writes_the_figures_of_the_presets_it_ran(tiny):
    out, result = tiny
    expected = ["fig08", "fig09", "fig10", "fig11", "fig12", "fig13"]
    for key in expected:
        check_png(out / f"{key}.png")
        assert str(out / f"{key}.png") in result.stdout
    assert not (out / "fig02.png").exists()  # predictability was not asked for
    for name in ("light_stability", "aibo"):
        folder = out / "runs" / name
        assert {"trajectory.npz", "metrics.json", "tb", ".hydra"} <= {p.name for p in folder.iterdir()}


def test_script_puts_the_figures_into_tensorboard(tiny):
    out, _ = tiny
    assert {"figures/fig08", "figures/fig09"} <= tensorboard_images(out / "runs" / "light_stability" / "tb")
    tags = tensorboard_images(out / "runs" / "aibo" / "tb")
    assert {f"figures/fig{n}" for n in (10, 11, 12, 13)} <= tags


def test_measurements_json(tiny):
    out, _ = tiny
    data = json.loads((out / "measurements.json").read_text())
    assert set(data["runs"]) == {"light_stability", "aibo"}
    assert data["runs"]["aibo"]["steps"] == 60 and data["runs"]["aibo"]["agents"] == 1
    figures = {claim["figure"] for claim in data["claims"].values()}
    assert figures == {"fig08", "fig09", "fig10", "fig11", "fig12", "fig13"}
    for claim in data["claims"].values():
        assert isinstance(claim["holds"], bool) and claim["paper"] and claim["criterion"]
    start, end = data["figures"]["fig12"]["window"]
    assert 0 <= start < end <= 60
    assert len(data["figures"]["fig13"]["true"]) >= 1


def test_script_replots_run_folders_identically(tiny, tmp_path, capsys, monkeypatch):
    """--runs on the folders the first call made: the same measurements, no new runs."""
    out, _ = tiny
    monkeypatch.chdir(tmp_path)
    runs = [str(out / "runs" / name) for name in ("light_stability", "aibo")]
    assert (
        script_here("--runs", *runs, "--out", str(tmp_path), "--no-tensorboard", capsys=capsys).returncode
        == 0
    )
    first = json.loads((out / "measurements.json").read_text())
    again = json.loads((tmp_path / "measurements.json").read_text())
    assert again["claims"] == first["claims"] and again["figures"] == first["figures"]
    for key in ("fig08", "fig13"):
        check_png(tmp_path / f"{key}.png")
    assert not (tmp_path / "runs").exists()
    # one preset replotted, given twice: a warning, and measurements.json keeps the other's entries
    result = script_here(
        "--runs", runs[0], runs[0], "--out", str(tmp_path), "--no-tensorboard", capsys=capsys
    )
    assert result.returncode == 0, result.stderr
    assert "are both light_stability runs; plotting only" in result.stderr
    assert result.stdout.count("fig08.png") == 1
    merged = json.loads((tmp_path / "measurements.json").read_text())
    assert merged["claims"] == first["claims"] and set(merged["runs"]) == {"light_stability", "aibo"}
    assert merged["runs"]["aibo"]["command"] == again["runs"]["aibo"]["command"] != merged["command"]


def test_script_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    result = script_here("--runs", str(tmp_path), "--out", str(tmp_path / "out"), capsys=capsys)
    assert result.returncode != 0 and "has no .hydra/config.yaml: not a run folder" in result.stderr
