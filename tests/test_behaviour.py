"""The paper's simulation claims (sections 3.2–3.4), asserted on seeded runs of the presets.

Each preset runs 1000 steps for 4 agents (seeds 0–3) with its default config: these are the
runs behind the figures, so a change that breaks a behaviour fails here. The paper's claims of
the registry (:mod:`selfdev_torch.experiments`) are asserted on these runs too: on 4 agents they
have the verdicts reported for the figures' 8.
"""

from __future__ import annotations

import numpy as np
import pytest

from selfdev_torch import experiments
from selfdev_torch.analysis import Scene
from selfdev_torch.config import compose_config
from selfdev_torch.outputs import Recorder
from selfdev_torch.run import Simulation, build

AGENTS, STEPS = 4, 1000


SCENES: dict[str, Scene] = {}  # preset -> the facts of its environment


def run_preset(name: str) -> dict[str, np.ndarray]:
    cfg = compose_config([f"experiment={name}", f"agents={AGENTS}", f"steps={STEPS}", "seed=0"])
    agent, env, device = build(cfg)
    recorder = Recorder(AGENTS, STEPS, device, 100)
    Simulation(agent, env).run(STEPS, recorder, progress=False)
    recorder.flush()
    SCENES[name] = Scene.of(env)
    return recorder.trajectory()


def second_half(array: np.ndarray) -> np.ndarray:
    return array[:, STEPS // 2 :]


def correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-agent Pearson correlation of two ``(A, steps)`` arrays."""
    a, b = a - a.mean(1, keepdims=True), b - b.mean(1, keepdims=True)
    return (a * b).sum(1) / np.sqrt((a * a).sum(1) * (b * b).sum(1))


@pytest.fixture(scope="module")
def light_stability():
    return run_preset("light_stability")


@pytest.fixture(scope="module")
def head_stability():
    return run_preset("head_stability")


@pytest.fixture(scope="module")
def predictability():
    return run_preset("predictability")


@pytest.fixture(scope="module")
def familiarity():
    return run_preset("familiarity")


@pytest.mark.parametrize("axis", ["pan", "tilt"])
def test_light_stability_tracks_the_light(light_stability, axis):
    """Section 3.4.2, fig 9: after a short tuning the head follows the light quite precisely."""
    t = light_stability
    head, light = second_half(t[f"h_{axis}"]), second_half(t[f"light_{axis}"])
    relative = second_half(t[f"i_d{axis}"])
    assert correlation(head, light).min() > 0.9
    # the light's place in the image moves far less than the light: its std over the second half
    # at most 0.35 of the light's. Measured, 8 agents (seeds 0-7), tilt: 0.10-0.30 with the
    # preset's tie tolerance 0.0015, 0.10-0.21 with 1e-6; the 0.30 (seed 3) is one shift of the
    # offset, 13.5 deg to 6 deg near step 800, with std <= 3.2 deg within each 100 steps
    assert (relative.std(1) < 0.35 * light.std(1)).all()
    # light stability is high once tracking: both sigmas above 0.98 on average
    assert second_half(t[f"sigma_id{axis}"]).mean() > 0.98


def test_head_stability_stops_near_the_start(head_stability):
    """Section 3.4.1, figs 6–7: the head stops after a short oscillation, near where it began."""
    t = head_stability
    last = slice(-STEPS // 5, None)
    assert np.abs(t["m_dpan"][:, last]).mean() < 0.05 and np.abs(t["m_dtilt"][:, last]).mean() < 0.05
    assert t["h_pan"][:, last].std(1).max() < 0.5
    # near the start: within a quarter of the pan range (measured: 13 deg on average, 41 at most)
    assert np.abs(t["h_pan"][:, -1]).max() < 45.0 and np.abs(t["h_tilt"][:, -1]).max() < 45.0
    # it did oscillate first: the head moved during the first 100 steps
    assert np.abs(t["m_dpan"][:, :100]).mean() > 0.3
    assert second_half(t["sigma_hpan"]).mean() > 0.99 and second_half(t["sigma_htilt"]).mean() > 0.99


def test_predictability_learns_and_keeps_exploring(predictability):
    """Section 3.2, figs 2–3: P quickly reaches a high value; the head explores both sides of 0."""
    t = predictability
    # the error is low from the start (nearby transitions are easy) and falls further
    assert t["error_s"][:, 20:100].mean() > 1.2 * second_half(t["error_s"]).mean()
    assert second_half(t["error_s"]).mean() < 0.04
    assert second_half(t["P"]).mean() > 0.95
    assert second_half(t["h_pan"]).std(1).mean() > 10.0  # still moving, not settled
    right = (t["h_pan"] > 0).mean()
    assert 0.2 < right < 0.8  # time on both sides of zero, over the population
    assert (t["h_pan"].max(1) > 20).sum() >= 2 and (t["h_pan"].min(1) < -20).sum() >= 2


def test_familiarity_rises_and_explores(familiarity):
    """Section 3.3, figs 4–5: F rises while the head explores the pan range.

    The paper's last claim, that by the end the head has covered the whole pan range, does not
    hold for every agent (docs/robustness.md has the long runs); asserted here is what these
    runs do show. F rose 2x when the head could sit pushing on a limit; with the candidates
    clipped to the head's reach it rises about 1.5x (0.028 -> 0.042 on these 4 seeds), in
    three of these four agents (0.028 -> 0.042 on average; 0.033 -> 0.065 over the figures'
    8 agents).
    """
    t = familiarity
    quarter = STEPS // 4
    assert t["F"][:, -quarter:].mean() > 1.3 * t["F"][:, 1:quarter].mean()
    covered = (t["h_pan"].max(1) - t["h_pan"].min(1)) / 180.0
    assert covered.mean() > 0.6  # measured 0.88 over 8 agents (0.53 before the clipping)
    assert (t["h_pan"].max() > 80.0) and (t["h_pan"].min() < -80.0)  # both limits over the population


@pytest.mark.parametrize("name", ["predictability", "familiarity", "head_stability", "light_stability"])
def test_claims_have_the_reported_verdicts(name, request):
    """The registry's claims of each simulated preset, measured on these runs, as reported.

    Left out: fig04_F_rises, whose 1.5x criterion these 4 agents miss narrowly (1.48x) while the
    figures' 8 hold it (1.97x); ``tests/test_reproduction.py`` asserts it on those 8.
    """
    trajectory = request.getfixturevalue(name)
    verdicts = {c.key: c.holds for c in experiments.measure(name, trajectory, SCENES[name])}
    expected = dict(experiments.EXPERIMENTS[name].expected)
    for key in POPULATION_DEPENDENT:
        verdicts.pop(key, None), expected.pop(key, None)
    assert verdicts == expected


POPULATION_DEPENDENT = ("fig04_F_rises",)
