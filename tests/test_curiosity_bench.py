"""The curiosity bench's measures and verdicts on hand-made values, its script end to end, and
(slow) docs/curiosity.json's verdicts measured again."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from selfdev_torch import curiosity_bench as bench

ROOT = Path(__file__).resolve().parent.parent


def test_measures_of_a_hand_made_trajectory():
    t = {
        # agent 0 sweeps -90..85 in 35-degree strides (6 of 18 bins); agent 1 stays at 0 (1 bin)
        "h_pan": np.array([[-90.0, -55.0, -20.0, 15.0, 50.0, 85.0], [0.0] * 6]),
        "on_distractor": np.array([[0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 0, 0]], dtype=float),
        "error_s": np.array([[0.9, 0.9, 0.9, 0.1, 0.5, 0.5], [0.3, 0.3, 0.3, 0.2, 0.4, 0.6]]),
    }
    m = bench.measures(t)
    np.testing.assert_allclose(m["on_distractor"], [2 / 6, 0.0])
    np.testing.assert_allclose(m["coverage"], [6 / 18, 1 / 18])
    # second half (steps 3-5) on the light: agent 0 only step 3 (0.1); agent 1 all (0.2, 0.4, 0.6)
    np.testing.assert_allclose(m["error_light"], [0.1, 0.4])
    # on the distractor: agent 0 at steps 4 and 5 (0.5, 0.5); agent 1 never (no value)
    np.testing.assert_allclose(m["error_distractor"], [0.5, np.nan])
    summary = bench.summarise({"error_distractor": m["error_distractor"]})["error_distractor"]
    assert summary["agents"] == 1 and summary["per_agent"] == [0.5, None] and summary["ci"] is None


def stat(mean: float, ci: float) -> dict:
    return {"mean": mean, "ci": ci}


def test_verdicts_against_chance_and_novelty():
    chance = stat(0.10, 0.02)  # [0.08, 0.12]
    assert bench.against_chance(stat(0.20, 0.05), chance) == "captured"  # [0.15, 0.25]
    assert bench.against_chance(stat(0.03, 0.04), chance) == "avoids"  # [-0.01, 0.07]
    assert bench.against_chance(stat(0.15, 0.05), chance) == "as chance"  # [0.10, 0.20]
    rows = {
        "learning progress": stat(0.03, 0.01), "increase in predictability": stat(0.2, 0.01),
        "novelty": stat(0.2, 0.05), "random head": chance,
    }  # fmt: skip
    results = {label: {"on_distractor": value} for label, value in rows.items()}
    verdicts = bench.verdicts(results)
    assert verdicts["novelty"] == "captured" and verdicts["learning progress"] == "avoids"
    assert verdicts["novelty above learning progress"] is True
    assert verdicts["novelty above increase in predictability"] is False


@pytest.mark.slow  # the script end to end (5 s); its report's parts are tested above
def test_script_writes_the_report(tmp_path):
    out = tmp_path / "docs"
    command = [sys.executable, str(ROOT / "scripts" / "curiosity.py"), "--agents", "2", "--steps", "12"]
    result = subprocess.run([*command, "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads((out / "curiosity.json").read_text())
    assert set(report["results"]) == set(bench.ROWS)
    assert report["meta"]["agents"] == 2 and (out / "figures" / "curiosity.png").stat().st_size > 0
    text = (out / "curiosity.md").read_text()
    assert text.count(bench.START) == 1 and "| novelty |" in text
    again = subprocess.run([*command, "--out", str(out), "--from-json", str(out / "curiosity.json")],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0 and (out / "curiosity.md").read_text() == text


def test_script_refuses_bad_sizes(tmp_path, capsys, monkeypatch):
    """Through the script's main here (its end-to-end run in a subprocess is the slow test above)."""
    monkeypatch.chdir(tmp_path)
    spec = importlib.util.spec_from_file_location("curiosity_script", ROOT / "scripts" / "curiosity.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    with pytest.raises(SystemExit) as exit_:
        script.main(["--agents", "1", "--out", str(tmp_path)])
    assert exit_.value.code == 2 and "--agents must be >= 2" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_documents_verdicts_hold():
    report = json.loads((ROOT / "docs" / "curiosity.json").read_text())
    meta = report["meta"]
    measured = bench.run_bench(meta["steps"], meta["agents"], meta["seed"])
    assert measured["verdicts"] == report["verdicts"]
    for label, row in report["results"].items():  # the same seeds: each mean within its interval
        for key in bench.METRICS:
            got, want = measured["results"][label][key]["mean"], row[key]["mean"]
            if want is None or row[key]["ci"] is None:
                assert got == want or row[key]["ci"] is None, (label, key, got)
                continue
            assert abs(got - want) <= row[key]["ci"] + 1e-9, (label, key, got)
