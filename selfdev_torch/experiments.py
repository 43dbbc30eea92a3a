"""The experiments as units: for each preset of ``conf/experiment/``, its figures, its paper claims
and the verdict REPRODUCTION.md reports for each claim.

One registry, :data:`EXPERIMENTS`, read by ``tests/test_behaviour.py``,
``tests/test_reproduction.py`` and ``scripts/plot_figures.py``. A claim is measured by one
function of :mod:`selfdev_torch.analysis` (its name is the claim's key) on a trajectory of
``(A, steps)`` arrays and the environment's facts (:meth:`Scene.of`); :func:`measure` gives the
population verdicts, :func:`selfdev_torch.analysis.per_agent` the verdict of each agent.

Expected verdicts are those of the figures' runs: each preset at its own length, 8 agents, seeds
0–7 (``False``: the paper's claim does not hold in our runs; REPRODUCTION.md says why).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfdev_torch.analysis import Claim, ClaimFunction, Scene, Trajectory, per_agent
from selfdev_torch.analysis import scene as sc
from selfdev_torch.analysis import simulation as sim


@dataclass(frozen=True)
class PaperClaim:
    """A claim of the paper: the function measuring it and the verdict reported on the figures' runs."""

    measure: ClaimFunction
    expected: bool

    @property
    def key(self) -> str:
        return self.measure.__name__


@dataclass(frozen=True)
class Plot:
    """One of the paper's figures: ``kind`` names how it is drawn (:mod:`selfdev_torch.figures`),
    ``series`` the trajectory keys drawn and their labels."""

    key: str
    kind: str  # "average", "pan", "motivations", "scene_pan", "detail", "map"
    title: str
    series: tuple[tuple[str, str], ...] = ()
    ylabel: str = ""


@dataclass(frozen=True)
class Experiment:
    """A preset of ``conf/experiment/<name>.yaml``, with its figures and its claims."""

    name: str
    section: str
    plots: tuple[Plot, ...]
    claims: tuple[PaperClaim, ...]

    @property
    def figures(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.plots)

    @property
    def expected(self) -> dict[str, bool]:
        return {c.key: c.expected for c in self.claims}


def _simulation(
    name: str, section: str, first: int, average: Plot, pan: str, *claims: PaperClaim
) -> Experiment:
    pan_plot = Plot(f"fig{first + 1:02d}", "pan", f"Fig. {first + 1}: h_pan under {pan}")
    return Experiment(name, section, (average, pan_plot), claims)


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        _simulation(
            "predictability",
            "3.2",
            2,
            Plot("fig02", "average", "Fig. 2: predictability P(t)", (("P", "P"),), "P"),
            "increase of predictability",
            PaperClaim(sim.fig02_P_high_quickly, True),
            PaperClaim(sim.fig02_small_oscillations, True),
            PaperClaim(sim.fig03_explores_around_zero, True),
        ),
        _simulation(
            "familiarity",
            "3.3",
            4,
            Plot("fig04", "average", "Fig. 4: familiarity F(t)", (("F", "F"),), "F"),
            "increase of familiarity",
            PaperClaim(sim.fig04_F_rises, True),
            PaperClaim(sim.fig04_oscillations, True),
            PaperClaim(sim.fig05_high_then_low, True),
            PaperClaim(sim.fig05_covers_pan_range, False),
        ),
        _simulation(
            "head_stability",
            "3.4.1",
            6,
            Plot(
                "fig06",
                "average",
                "Fig. 6: head stability",
                (("sigma_hpan", "σ_hpan"), ("sigma_htilt", "σ_htilt")),
                "σ",
            ),
            "maximisation of head stability",
            PaperClaim(sim.fig06_head_stability_rapid, True),
            PaperClaim(sim.fig07_stops_near_start, True),
        ),
        _simulation(
            "light_stability",
            "3.4.2",
            8,
            Plot(
                "fig08",
                "average",
                "Fig. 8: light stability",
                (("sigma_idpan", "σ_idpan"), ("sigma_idtilt", "σ_idtilt")),
                "σ",
            ),
            "maximisation of light stability",
            PaperClaim(sim.fig08_tilt_before_pan, True),
            PaperClaim(sim.fig09_tracks_light, True),
        ),
        Experiment(
            "aibo",
            "4",
            (
                Plot("fig10", "motivations", "Fig. 10: the six motivational variables"),
                Plot("fig11", "scene_pan", "Fig. 11: head pan and perceived light, robot weighting"),
                Plot("fig12", "detail", "Fig. 12: detail of fig. 11"),
                Plot("fig13", "map", "Fig. 13: pan-tilt trajectory and local light maxima"),
            ),
            (
                PaperClaim(sc.fig10_weighted_variables_high, True),
                PaperClaim(sc.fig10_plateau_while_P_F_rise, False),
                PaperClaim(sc.fig10_head_stability_lower, False),
                PaperClaim(sc.fig11_settles_and_moves_on, True),
                PaperClaim(sc.fig12_back_and_forth, True),
                PaperClaim(sc.fig13_map_of_maxima, True),
                PaperClaim(sc.fig13_concentrated_search, True),
            ),
        ),
    )
}


def measure(name: str, trajectory: Trajectory, scene: Scene) -> list[Claim]:
    """The claims of experiment ``name`` measured on a run's trajectory, in the registry's order."""
    return [c.measure(trajectory, scene) for c in EXPERIMENTS[name].claims]


def verdicts_per_agent(name: str, trajectory: Trajectory, scene: Scene) -> dict[str, np.ndarray]:
    """Each claim of experiment ``name`` judged on each agent alone: key → ``(A,)`` booleans."""
    return {c.key: per_agent(c.measure, trajectory, scene) for c in EXPERIMENTS[name].claims}


def expected_verdicts() -> dict[str, bool]:
    """Every claim's key and its reported verdict, over all experiments."""
    return {key: value for e in EXPERIMENTS.values() for key, value in e.expected.items()}


def experiment_of_claim(key: str) -> Experiment:
    """The experiment a claim belongs to."""
    return next(e for e in EXPERIMENTS.values() if key in e.expected)
