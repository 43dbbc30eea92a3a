"""The paper's figures 2–13 drawn from run folders, as the registry (:mod:`selfdev_torch.experiments`)
lists them: one PNG per figure (6 x 3.5 in at 120 dpi) and a TensorBoard image ``figures/figNN``.

:func:`figures_of` gives the figures of a run's experiment as callables, and what they chose
(fig 12's window, fig 13's maxima) for ``measurements.json``. Each :class:`~selfdev_torch.experiments.Plot`'s
``kind`` says how it is drawn:

=============  ===========================================================================
average        running means (50 steps) of the drawn agent, the population mean's as a dash
pan            the drawn agent's h_pan, its running mean, light_pan, the other agents' means
motivations    fig 10: the six motivational variables, running means of the drawn agent
scene_pan      fig 11: h_pan, its running mean and the perceived light's world pan
detail         fig 12: a stretch of fig 11 chosen by :func:`~selfdev_torch.analysis.detail_window`
map            fig 13: pan-tilt trajectory, the maxima found and the scene's true maxima
=============  ===========================================================================
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from selfdev_torch import analysis  # noqa: E402
from selfdev_torch.analysis import AVERAGE_WINDOW, FIND_MAXIMA, TOLERANCE, running_mean  # noqa: E402
from selfdev_torch.experiments import EXPERIMENTS, Plot  # noqa: E402
from selfdev_torch.runs import Run  # noqa: E402

SIZE, DPI = (6.0, 3.5), 120
COLOURS = {"head": "tab:blue", "average": "navy", "light": "tab:orange", "limit": "0.6"}


def new_figure(rows: int = 1) -> tuple[Figure, list[Any]]:
    figure = Figure(figsize=SIZE, dpi=DPI, layout="constrained")
    axes = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3, linewidth=0.5)
    axes[-1].set_xlabel("time step t", fontsize=9)
    return figure, list(axes)


def legend_below(figure: Figure, ax: Any, columns: int = 4) -> None:
    """The axes' legend outside, under the plot, so it never hides a curve."""
    handles, labels = ax.get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncols=columns, fontsize=7, frameon=False)


def average_figure(run: Run, agent: int, keys: Sequence[tuple[str, str]], title: str, ylabel: str) -> Figure:
    """Running means (``AVERAGE_WINDOW`` steps, from t = 1) of the drawn agent and of the population mean."""
    figure, (ax,) = new_figure()
    t = np.arange(1, run.steps)
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:orange"]
    for (key, label), colour in zip(keys, colours, strict=False):
        values = run.trajectory[key][:, 1:]
        ax.plot(
            t,
            running_mean(values[agent]),
            color=colour,
            linewidth=1.3,
            label=f"{label}, agent {agent}",
        )
        if run.agents > 1:
            population = running_mean(values.mean(0))
            label = f"{label}, mean of {run.agents} agents"
            ax.plot(t, population, color=colour, linewidth=1.0, linestyle="--", alpha=0.8, label=label)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.set_title(f"{title} ({AVERAGE_WINDOW}-step running mean)", fontsize=9)
    legend_below(figure, ax, columns=2 if len(keys) > 1 else 4)
    return figure


def pan_figure(
    run: Run,
    agent: int,
    title: str,
    window: tuple[int, int] | None = None,
    maxima: analysis.Maxima | None = None,
    others: bool = False,
) -> Figure:
    """The drawn agent's h_pan, its running mean and light_pan over ``window`` (default: all).

    ``others``: the other agents' running means of h_pan as thin grey lines; ``maxima``: the pan
    of each maximum found, as dotted lines labelled with (pan, tilt). A window zooms the pan axis
    on what it shows; the whole run shows the head limits.
    """
    figure, (ax,) = new_figure()
    start, end = window or (0, run.steps)
    t = np.arange(start, end)
    a = agent
    head, light = run.trajectory["h_pan"], run.trajectory["light_pan"]
    if others and run.agents > 1:
        for i, other in enumerate(np.delete(np.arange(run.agents), a)):
            label = f"h_pan {AVERAGE_WINDOW}-step mean, other agents" if i == 0 else None
            ax.plot(t, running_mean(head[other])[start:end], color="0.75", linewidth=0.7, label=label)
    light_label = "perceived light (world pan)" if run.scene.maxima is not None else "light_pan"
    ax.plot(t, light[a, start:end], color=COLOURS["light"], linewidth=0.8, label=light_label)
    ax.plot(t, head[a, start:end], color=COLOURS["head"], linewidth=0.9, label="h_pan")
    average = running_mean(head[a])[start:end]
    ax.plot(t, average, color=COLOURS["average"], linewidth=1.6, label=f"h_pan, {AVERAGE_WINDOW}-step mean")
    if window is None:
        for i, limit in enumerate(run.scene.pan_limits):
            label = "head limits" if i == 0 else None
            ax.axhline(limit, color=COLOURS["limit"], linestyle="--", linewidth=0.8, label=label)
    else:
        shown = np.concatenate([head[a, start:end], light[a, start:end]])
        ax.set_ylim(shown.min() - 5, shown.max() + 5)
    if maxima is not None:
        low, high = ax.get_ylim()
        for i, (pan, tilt) in enumerate(maxima.positions):
            if not low <= pan <= high:
                continue
            ax.axhline(
                pan, color="0.35", linestyle=":", linewidth=0.8, label="maxima found" if i == 0 else None
            )
            ax.annotate(
                f"({pan:.0f}, {tilt:.0f})",
                (1.0, pan),
                xycoords=("axes fraction", "data"),
                xytext=(2, 0),
                textcoords="offset points",
                fontsize=6,
                va="center",
            )
    ax.set_ylabel("pan (degrees)", fontsize=9)
    ax.set_xlim(start, end - 1)
    ax.set_title(f"{title} (agent {a})", fontsize=9)
    legend_below(figure, ax, columns=3)
    return figure


def motivation_figure(run: Run, agent: int) -> Figure:
    """Fig 10: the six motivational variables, P and the σ above, F below (their scales differ)."""
    figure, (top, bottom) = new_figure(rows=2)
    t = np.arange(1, run.steps)
    names = [
        ("P", "P"),
        ("sigma_idpan", "σ_idpan"),
        ("sigma_idtilt", "σ_idtilt"),
        ("sigma_hpan", "σ_hpan (α = 0)"),
        ("sigma_htilt", "σ_htilt (α = 0)"),
    ]
    styles = ["-", "-", "-", "--", "--"]
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown"]
    for (key, label), style, colour in zip(names, styles, colours, strict=True):
        values = running_mean(run.trajectory[key][agent, 1:])
        top.plot(t, values, style, color=colour, linewidth=1.1, label=label)
    values = running_mean(run.trajectory["F"][agent, 1:])
    bottom.plot(t, values, color="tab:orange", linewidth=1.1, label="F")
    top.set_ylabel("P, σ", fontsize=9)
    bottom.set_ylabel("F", fontsize=9)
    top.set_title(
        f"Fig. 10: the six motivational variables, agent {agent} ({AVERAGE_WINDOW}-step running means)",
        fontsize=9,
    )
    handles, labels = top.get_legend_handles_labels()
    more, names_more = bottom.get_legend_handles_labels()
    figure.legend(
        handles + more, labels + names_more, loc="outside lower center", ncols=6, fontsize=7, frameon=False
    )
    return figure


def map_figure(run: Run, agent: int, maxima: analysis.Maxima, match: analysis.Match | None) -> Figure:
    """Fig 13: the head's pan-tilt trajectory, the maxima it found (area ~ dwell), the true maxima."""
    figure, (ax,) = new_figure()
    t, a = run.trajectory, agent
    ax.plot(
        t["h_pan"][a],
        t["h_tilt"][a],
        color=COLOURS["head"],
        linewidth=0.4,
        alpha=0.6,
        label="head (h_pan, h_tilt)",
    )
    if len(maxima):
        area = 20 + 280 * maxima.dwell / maxima.dwell.max()
        ax.scatter(
            *maxima.positions.T,
            s=area,
            color="tab:red",
            alpha=0.6,
            edgecolor="darkred",
            label="maxima found\n(area ~ dwell)",
            zorder=3,
        )
    true = run.scene.maxima
    if true is not None:
        hit = match.found_index >= 0 if match is not None else np.zeros(len(true), bool)
        ax.scatter(*true[hit].T, marker="x", color="black", s=40, label="true maxima,\nfound", zorder=4)
        ax.scatter(*true[~hit].T, marker="x", color="0.55", s=40, label="true maxima,\nmissed", zorder=4)
    (p0, p1), (q0, q1) = run.scene.pan_limits, run.scene.tilt_limits
    limits = matplotlib.patches.Rectangle(
        (p0, q0),
        p1 - p0,
        q1 - q0,
        fill=False,
        linestyle="--",
        edgecolor=COLOURS["limit"],
        linewidth=0.8,
        label="head limits",
    )
    ax.add_patch(limits)
    ax.set_xlim(p0 - 5, p1 + 5)
    ax.set_ylim(q0 - 5, q1 + 5)
    ax.set_aspect("equal")
    ax.set_xlabel("pan (degrees)", fontsize=9)
    ax.set_ylabel("tilt (degrees)", fontsize=9)
    found = match.matched if match is not None else 0
    total = len(true) if true is not None else 0
    ax.set_title(
        f"Fig. 13: pan-tilt trajectory and local light maxima, agent {a}\n{len(maxima)} found, "
        f"{found} of the {total} true ones within {TOLERANCE:g}°",
        fontsize=9,
    )
    figure.legend(loc="outside right upper", fontsize=7, frameon=False)
    return figure


def figures_of(run: Run, agent: int, extra: dict[str, Any]) -> dict[str, Callable[[], Figure]]:
    """The figures of ``run``'s experiment as callables; what they chose goes into ``extra``."""
    experiment = EXPERIMENTS.get(run.name)
    if experiment is None:
        return {}
    kinds = {plot.kind for plot in experiment.plots}
    scene = _scene_choices(run, agent, extra) if kinds & {"scene_pan", "detail", "map"} else None
    return {plot.key: _drawer(run, agent, plot, scene) for plot in experiment.plots}


def _drawer(run: Run, agent: int, plot: Plot, scene: dict[str, Any] | None) -> Callable[[], Figure]:
    if plot.kind == "average":
        return lambda: average_figure(run, agent, plot.series, plot.title, plot.ylabel)
    if plot.kind == "pan":
        return lambda: pan_figure(run, agent, plot.title, others=True)
    if plot.kind == "motivations":
        return lambda: motivation_figure(run, agent)
    assert scene is not None
    maxima, match, window = scene["maxima"], scene["match"], scene["window"]
    if plot.kind == "scene_pan":
        return lambda: pan_figure(run, agent, plot.title, maxima=maxima)
    if plot.kind == "detail":
        title = f"{plot.title}, steps {window[0]}-{window[1] - 1}"
        return lambda: pan_figure(run, agent, title, window=window, maxima=maxima)
    if plot.kind == "map":
        return lambda: map_figure(run, agent, maxima, match)
    raise ValueError(f"{plot.key}: unknown figure kind {plot.kind!r}")


def _scene_choices(run: Run, agent: int, extra: dict[str, Any]) -> dict[str, Any]:
    """The drawn agent's maxima, their match to the true ones and fig 12's window, also into ``extra``."""
    t = run.trajectory
    maxima = analysis.find_maxima(t["light_pan"][agent], t["light_tilt"][agent], **FIND_MAXIMA)
    true = run.scene.maxima
    match = analysis.match_maxima(maxima.positions, true, TOLERANCE) if true is not None else None
    window = analysis.detail_window(maxima, run.steps)
    pair, switches = analysis.switched_pair(maxima)
    extra["fig12"] = {
        "agent": agent,
        "window": list(window),
        "rule": "selfdev_torch.analysis.detail_window: the window holding the most switches "
        "between the two maxima the head switches between most often",
        "pair": list(pair) if pair else None,
        "pair_positions": maxima.positions[list(pair)] if pair else None,
        "switches_between_pair": len(switches),
        "switches_between_pair_in_window": sum(window[0] <= s < window[1] for s in switches),
    }
    extra["fig13"] = {
        "agent": agent,
        "found": {"positions": maxima.positions, "dwell": maxima.dwell, "visits": maxima.visits},
        "true": true if true is not None else [],
        "match": match.as_dict() if match is not None else None,
        "find_maxima": FIND_MAXIMA,
    }
    return {"maxima": maxima, "match": match, "window": window}


def save(figure: Figure, path: Path) -> None:
    """The figure as a PNG of 256 colours (a line plot needs no more; a third of the RGBA size)."""
    from PIL import Image

    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=DPI, format="png")
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def to_tensorboard(run: Run, figures: dict[str, Figure]) -> None:
    """Each figure as an image ``figures/figNN`` into the run's ``tb/`` (step = the run's steps)."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run.tensorboard))
    try:
        for key, figure in figures.items():
            writer.add_figure(f"figures/{key}", figure, global_step=run.steps, close=False)
    finally:
        writer.close()
