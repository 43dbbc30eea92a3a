"""The planners' comparison (grid against cem): its summaries by hand, the script end to end in
a subprocess, and (slow) docs/planners.json reproduced."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from selfdev_torch import planners
from selfdev_torch.outputs import machine, same_machine

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "compare_planners.py"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def test_summaries_by_hand():
    # 2 probes x 3 agents; cem − grid = [[0.1, 0, -0.1], [0.1, 0, 0.1]]
    grid = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    cem = grid + np.array([[0.1, 0.0, -0.1], [0.1, 0.0, 0.1]])
    scores = {"anticipated_grid": grid, "anticipated_cem": cem, "true_grid": grid, "true_cem": grid}
    summary = planners.summarise(scores)
    assert summary["probes"] == 2
    assert summary["anticipated"]["grid"]["mean"] == pytest.approx(2.0)
    # per agent: gap 0.1, 0, 0 -> mean 1/30; above: 1, 0, 1/2 -> 0.5; below: 0, 0, 1/2 -> 1/6
    assert summary["anticipated_cem_minus_grid"]["mean"] == pytest.approx(0.1 / 3)
    assert summary["share_cem_above_grid"]["mean"] == pytest.approx(0.5)
    assert summary["share_grid_above_cem"]["mean"] == pytest.approx(1 / 6)
    # a share's interval stays within [0, 1]
    low, high = summary["share_cem_above_grid"]["interval95"]
    assert low == 0.0 and high == 1.0
    assert planners.share(np.array([True, True, False, True]))["passed"] == 3


def script(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), *args]
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)


def test_the_script_writes_the_report_and_redraws_it(tmp_path):
    out = tmp_path / "out"
    args = ("--agents", "2", "--steps", "100", "--every", "40", "--presets", "head_stability")
    done = script(*args, "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "planners.json").read_text())
    assert {key: report["meta"][key] for key in ("cpu", "torch")} == machine()  # where it was run
    result = report["results"]["head_stability"]
    assert set(result) == {"grid", "cem"}
    for planner in result.values():
        assert planner["agents"] == 2 and planner["steps"] == 100 and planner["scores"]["probes"] == 3
        assert planner["ms_per_step"] > 0
        assert set(planner["checks"]) == {"stops_near_start"}
        assert set(planner["claims"]) == {"fig06_head_stability_rapid", "fig07_stops_near_start"}
    text = (out / "planners.md").read_text()
    assert "| head_stability | 100 | `stops_near_start` (target ≥ 90%) |" in text
    assert text.count("| head_stability | grid |") == 1 and text.count("| head_stability | cem |") == 1
    # redrawn from its JSON, the same document
    assert (
        compare_planners().main(["--from-json", str(out / "planners.json"), "--out", str(tmp_path / "again")])
        == 0
    )
    assert (tmp_path / "again" / "planners.md").read_text() == text
    assert sorted(p.name for p in out.iterdir()) == ["planners.json", "planners.md"]  # no temporaries


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("--agents", "0"), "--agents"),
        (("--steps", "5"), "--steps"),
        (("--from-json", "nothing.json"), "--from-json"),
    ],
)
def test_bad_arguments_are_one_line_and_write_nothing(args, says, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert compare_planners().main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and says in err
    assert not list(tmp_path.iterdir())


def compare_planners():
    """scripts/compare_planners.py as a module (its main takes argv)."""
    spec = importlib.util.spec_from_file_location("compare_planners", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


REPORT = ROOT / "docs" / "planners.json"


MARGIN = 3  # agents of 16


@pytest.mark.slow
@pytest.mark.parametrize("preset", planners.PRESETS)
def test_docs_planners_json_reproduces(preset):
    """docs/planners.md's verdicts and rewards: the same populations give them again (timings aside)."""
    report = json.loads(REPORT.read_text())
    meta, expected = report["meta"], report["results"][preset]
    for planner, want in expected.items():
        got = planners.run(preset, planner, want["steps"], meta["agents"], meta["seed"], meta["every"])
        if same_machine(meta):  # the CPU and torch that wrote the file (its meta says which)
            assert got["checks"] == want["checks"], planner
            assert got["claims"] == want["claims"], planner
            assert _flat(got["moves"]) == pytest.approx(_flat(want["moves"])), planner
            assert _flat(got["scores"]) == pytest.approx(_flat(want["scores"]), rel=1e-5, abs=1e-7), planner
            continue
        # on another, float rounding moves near-ties (an AVX2 AMD EPYC: head_stability's grid
        # moves exact and its probe shares one probe apart, CEM's moves 0.005 apart;
        # predictability's counts moved), so counts within MARGIN agents, shares and scores
        # within 0.05
        for group in ("checks", "claims"):
            for key, check in want[group].items():
                assert abs(got[group][key]["passed"] - check["passed"]) <= MARGIN, (planner, key)
        # moves: familiarity's CEM mean move 0.91 for 1.09 degrees there, so within a fifth
        assert _flat(got["moves"]) == pytest.approx(_flat(want["moves"]), rel=0.2, abs=0.05), planner
        assert _flat(got["scores"]) == pytest.approx(_flat(want["scores"]), abs=0.05), planner


def _flat(tree, prefix=""):
    """A nested dict of numbers and lists as one ``{path: number}`` dict (for approx)."""
    if isinstance(tree, dict):
        return {k: v for key, value in tree.items() for k, v in _flat(value, f"{prefix}/{key}").items()}
    if isinstance(tree, list):
        return {k: v for i, value in enumerate(tree) for k, v in _flat(value, f"{prefix}/{i}").items()}
    return {prefix: tree}
