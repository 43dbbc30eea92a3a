"""The robustness report's measures on hand-made trajectories, and (slow) its verdicts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from selfdev_torch import robustness
from selfdev_torch.analysis import Scene
from selfdev_torch.outputs import machine, same_machine

ROOT = Path(__file__).resolve().parent.parent
SCENE = Scene((-90.0, 90.0), (-45.0, 45.0), (0.0, 0.0), None, 100)


def test_check_share_and_interval():
    check = robustness.Check("k", "c", np.array([True] * 8 + [False] * 2), 0.9).as_dict()
    # Wilson, 8 of 10, z = 1.96: (0.8 + 0.19208 -+ 0.31616) / 1.38416
    assert check["interval95"] == pytest.approx([0.4902, 0.9433], abs=1e-4)
    assert (check["share"], check["holds"], check["failing_agents"]) == (0.8, False, [8, 9])


def test_at_limit_within_a_degree_of_any_limit():
    t = {"h_pan": np.array([[0.0, 89.5, -89.0, 10.0]]), "h_tilt": np.array([[0.0, 0.0, 0.0, -44.2]])}
    assert robustness.at_limit(t, SCENE).tolist() == [[False, True, True, True]]


def test_tracking_events_lost_then_regained():
    steps = np.arange(1000)
    light = 40 * np.sin(2 * math.pi * steps / 100)
    head = light.copy()
    head[400:600] = -90.0  # pinned at a limit for two periods, then tracking again
    t = {"h_pan": head[None], "light_pan": light[None]}
    (events,) = robustness.tracking_events(t, 100)
    assert len(events["lost"]) == 1 and 400 <= events["lost"][0] < 450
    assert len(events["regained"]) == 1 and 600 <= events["regained"][0] < 700


def test_coverage_is_the_visited_share_of_the_pan_range():
    t = {"h_pan": np.array([[0.0, 45.0, -45.0, 90.0]])}
    assert robustness.coverage(t, SCENE, 3).tolist() == [0.5]
    assert robustness.coverage(t, SCENE, 4).tolist() == [0.75]


def test_head_stability_check_by_agent():
    steps = 400
    still_near = np.zeros(steps)
    still_far = np.full(steps, 30.0)
    moving = np.concatenate([np.zeros(200), np.tile([0.0, 3.0], 100)])  # near, but not still
    pan = np.stack([still_near, still_far, moving])
    t = {
        "h_pan": pan,
        "h_tilt": np.zeros_like(pan),
        "m_dpan": np.diff(pan, prepend=0, axis=1),
        "m_dtilt": np.zeros_like(pan),
    }
    result = robustness.evaluate("head_stability", t, SCENE).as_dict()
    check = result["checks"]["stops_near_start"]
    assert check["passed"] == 1 and check["failing_agents"] == [1, 2]
    assert result["per_agent"]["stop_distance"] == [0.0, 30.0, 3.0]


def test_a_short_population_run_is_evaluated_for_every_preset():
    for name in ("light_stability", "predictability"):
        t, scene = robustness.run_population(name, 120, 2, 7)
        result = robustness.evaluate(name, t, scene).as_dict()
        assert result["agents"] == 2 and result["steps"] == 120
        assert all(0 <= c["passed"] <= 2 for c in result["checks"].values())


def test_a_report_compares_exactly_only_on_the_machine_that_wrote_it():
    here = machine()
    assert here["cpu"] and here["torch"]
    assert same_machine({"agents": 32, **here})
    assert not same_machine({**here, "cpu": here["cpu"] + " (another)"})
    assert not same_machine({**here, "torch": "0.0"})
    assert not same_machine({"agents": 32})  # a file from before the meta recorded the machine


@pytest.mark.slow
@pytest.mark.parametrize("name", list(robustness.PRESETS))
def test_report_verdicts(name):
    """docs/robustness.md's verdicts: the preset's population gives the same counts again."""
    report = json.loads((ROOT / "docs" / "robustness.json").read_text())
    meta, expected = report["meta"], report["results"][name]
    steps = robustness.PRESETS[name]
    t, scene = robustness.run_population(name, steps, meta["agents"], meta["seed"])
    result = robustness.evaluate(name, t, scene).as_dict()
    # exact on the CPU and torch that wrote the file (its meta says which); on another, float
    # rounding moves near-ties and an agent's run can then part (an AVX2 AMD EPYC: predictability
    # both_sides 28 for 29 of 32), so within 3 agents
    exact = same_machine(meta)
    for key, check in expected["checks"].items():
        measured = result["checks"][key]
        if exact:
            assert (measured["passed"], measured["holds"]) == (check["passed"], check["holds"]), key
        else:
            assert abs(measured["passed"] - check["passed"]) <= 3, key


def test_landscape_reproduces_the_agents_own_anticipation_and_outcome():
    """At a probed step, the chosen candidate's predicted reward is the one the run recorded, and
    its true reward is eq 11 on the Motiv the run then reached (light stability: σ_idpan + σ_idtilt)."""
    from selfdev_torch.landscape import landscapes

    t, found = landscapes("light_stability", 5, 120, [40, 80, 110])
    assert [f.step for f in found] == [40, 80, 110]
    for f in found:
        executed = np.array([t["m_dpan"][0, f.step], t["m_dtilt"][0, f.step]])
        chosen = int(np.argmin(np.abs(f.commands - executed).sum(1)))
        assert np.allclose(f.commands[chosen], executed, atol=1e-4)
        assert f.predicted[chosen] == pytest.approx(t["reward"][0, f.step], abs=1e-5)
        after = t["sigma_idpan"][0, f.step + 1] + t["sigma_idtilt"][0, f.step + 1]
        assert f.true[chosen] == pytest.approx(after, abs=1e-5)
        assert f.predicted.shape == f.true.shape == (49,) and not f.pushes.any()
