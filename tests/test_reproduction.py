"""The paper's claims (sections 3.2–3.4 and 4) on the seeded full-length runs behind REPRODUCTION.md.

Each preset runs at its own length (1000 steps for the simulation, 3000 for ``aibo``) for 8
agents, seeds 0–7: the runs of ``scripts/plot_figures.py``'s defaults, whose numbers are in
``docs/figures/measurements.json``. Every claim of the registry (:mod:`selfdev_torch.experiments`)
is asserted to have the verdict it records, the one REPRODUCTION.md reports (:data:`EXPECTED`): a
claim that starts or stops holding fails here, and the report must then be regenerated and its
text revised.

``tests/test_behaviour.py`` asserts the simulated behaviours on 4 agents in the default suite;
this module adds the population of the figures, the paper's claims one by one, and section 4.
Run with ``pytest -m slow`` (a few minutes on 2 cores).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from selfdev_torch import analysis, experiments
from selfdev_torch.analysis import FIND_MAXIMA, TOLERANCE
from selfdev_torch.config import compose_config
from selfdev_torch.outputs import Recorder
from selfdev_torch.run import Simulation, build

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow

AGENTS, SEED = 8, 0

# claim -> the verdict REPRODUCTION.md reports (False: the paper's claim does not hold in our runs)
EXPECTED = experiments.expected_verdicts()


def run_preset(name: str) -> tuple[dict[str, np.ndarray], analysis.Scene]:
    """The preset's run at its own length for AGENTS agents, in memory; and its scene."""
    cfg = compose_config([f"experiment={name}", f"agents={AGENTS}", f"seed={SEED}"])
    agent, env, device = build(cfg)
    recorder = Recorder(AGENTS, cfg.steps, device, cfg.log.flush_every)
    Simulation(agent, env, cfg.seed).run(cfg.steps, recorder, progress=False)
    recorder.flush()
    return recorder.trajectory(), analysis.Scene.of(env)


_RUNS: dict[str, tuple[dict[str, np.ndarray], analysis.Scene]] = {}


def preset_run(name: str) -> tuple[dict[str, np.ndarray], analysis.Scene]:
    if name not in _RUNS:
        _RUNS[name] = run_preset(name)
    return _RUNS[name]


def claims_of(name: str) -> dict[str, analysis.Claim]:
    trajectory, scene = preset_run(name)
    return {c.key: c for c in experiments.measure(name, trajectory, scene)}


@pytest.mark.parametrize("key", list(EXPECTED))
def test_claim_has_the_reported_verdict(key):
    claim = claims_of(experiments.experiment_of_claim(key).name)[key]
    numbers = json.dumps(claim.as_dict()["numbers"])
    assert claim.holds == EXPECTED[key], f"{key}: {claim.criterion}\nmeasured: {numbers}"


def test_every_claim_is_expected():
    keys = {key for name in experiments.EXPERIMENTS for key in claims_of(name)}
    assert keys == set(EXPECTED)


def test_predictability_learns_then_keeps_exploring():
    """Section 3.2: Πs's error falls below its early level; the population visits both sides."""
    t, _ = preset_run("predictability")
    late = slice(500, None)
    assert t["error_s"][:, 20:50].mean() > 1.3 * t["error_s"][:, late].mean()
    assert (t["h_pan"].max(1) > 20).sum() >= 3 and (t["h_pan"].min(1) < -20).sum() >= 3


def test_familiarity_covers_most_of_the_range_but_not_every_agent():
    """Section 3.3, the shortfall: most agents now cross the whole pan range (88% of its bins on
    average; 54% when pushing into a limit was a candidate), but not all, and some still end at a
    head limit (2 of 8; 7 before)."""
    claim = claims_of("familiarity")["fig05_covers_pan_range"]
    assert claim.numbers["bins_visited_by_population"] == 1.0  # both sides, over the population
    assert claim.numbers["bins_visited_mean"] > 0.8
    assert min(claim.numbers["bins_visited_per_agent"]) < 0.9 and not claim.holds
    assert 1 <= claim.numbers["agents_ending_at_a_head_limit"] <= AGENTS // 2


def test_light_scene_tracking_moves_on_to_other_maxima():
    """Section 4: every agent settles on several local maxima, found within a degree on average."""
    t, scene = preset_run("aibo")
    for a in range(AGENTS):
        found = analysis.find_maxima(t["light_pan"][a], t["light_tilt"][a], **FIND_MAXIMA)
        match = analysis.match_maxima(found.positions, scene.maxima, TOLERANCE)
        assert len(found) > 1 and found.switches >= 1, a
        assert match.matched > 1 and np.nanmean(match.error) < 1.5, (a, match.as_dict())
        assert (found.labels >= 0).mean() > 0.5  # the perceived light is settled most of the time


def test_committed_measurements_agree():
    """docs/figures/measurements.json, behind REPRODUCTION.md, reports these same verdicts."""
    path = ROOT / "docs" / "figures" / "measurements.json"
    assert path.is_file(), "docs/figures/measurements.json is committed; regenerate it with plot_figures.py"
    reported = json.loads(path.read_text())
    assert {key: claim["holds"] for key, claim in reported["claims"].items()} == EXPECTED
    for name, info in reported["runs"].items():
        assert info["agents"] == AGENTS and info["seed"] == SEED, name
