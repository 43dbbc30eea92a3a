"""The paper's figures 2–13, redrawn from runs of the presets, with the numbers behind REPRODUCTION.md.

    .venv/bin/python scripts/plot_figures.py --out docs/figures           # runs the presets itself
    .venv/bin/python scripts/plot_figures.py --runs outputs/aibo/<date_time> outputs/familiarity/<...>
    .venv/bin/python scripts/plot_figures.py --steps 60 --agents 1 --experiments light_stability

Without ``--runs`` it runs each needed preset in-process (``selfdev_torch.run.run`` on
``compose_config(["experiment=<name>", "agents=…", "seed=…"])``) into ``<out>/runs/<name>/``,
a run folder like the app's (``trajectory.npz``, ``metrics.json``, ``tb/``, ``.hydra/``).
``--runs`` takes such folders instead and matches each to its preset by the config's ``name``.

Figures (PNG, 6 x 3.5 in at 120 dpi), one per figure of the paper, each written to
``<out>/figNN.png`` and, as an image tagged ``figures/figNN``, into the TensorBoard log ``tb/``
of the run it comes from:

=======  ================  ========================================================================
fig02    predictability    P(t): agent 0's 50-step running mean, the population mean's as a dash
fig03    predictability    agent 0's h_pan, its 50-step running mean, and light_pan
fig04    familiarity       F(t), as fig02
fig05    familiarity       h_pan, as fig03
fig06    head_stability    σ_hpan, σ_htilt, as fig02
fig07    head_stability    h_pan, as fig03
fig08    light_stability   σ_idpan, σ_idtilt, as fig02
fig09    light_stability   h_pan, as fig03
fig10    aibo              the six motivational variables, 50-step running means of agent 0
fig11    aibo              h_pan, its running mean and the perceived light's world pan, agent 0
fig12    aibo              a detail of fig11 chosen by ``analysis.detail_window``
fig13    aibo              pan-tilt trajectory, the local maxima found (``analysis.find_maxima``)
                           and the scene's true maxima
=======  ================  ========================================================================

``<out>/measurements.json`` holds, for every claim of the paper these figures support, the
numbers computed from the runs (``selfdev_torch.analysis``), the criterion and its verdict. It
is updated preset by preset: the presets plotted replace their entries, the others keep theirs
(each run's entry names the command that made it).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import shutil
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from selfdev_torch import analysis  # noqa: E402
from selfdev_torch.analysis import AVERAGE_WINDOW, Scene, running_mean  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FIGURES = {  # preset -> its figures, in the paper's order
    "predictability": ("fig02", "fig03"),
    "familiarity": ("fig04", "fig05"),
    "head_stability": ("fig06", "fig07"),
    "light_stability": ("fig08", "fig09"),
    "aibo": ("fig10", "fig11", "fig12", "fig13"),
}
SIZE, DPI = (6.0, 3.5), 120
MAXIMA = {"still": 1.5, "min_run": 5, "radius": 5.0}  # find_maxima: a pixel of the camera is 1.3 deg
TOLERANCE = 5.0  # degrees between a found and a true maximum for a match
COLOURS = {"head": "tab:blue", "average": "navy", "light": "tab:orange", "limit": "0.6"}


@dataclass
class Run:
    """One run folder: its preset ``name``, config, trajectory ``(A, steps)`` arrays and scene."""

    name: str
    folder: Path
    cfg: DictConfig
    trajectory: dict[str, np.ndarray]
    scene: Scene
    agent: int = 0  # the agent drawn in the figures

    @property
    def steps(self) -> int:
        return int(self.trajectory["P"].shape[-1])

    @property
    def agents(self) -> int:
        return int(self.trajectory["P"].shape[0])


# --- runs ---------------------------------------------------------------------------------------


def scene_of(cfg: DictConfig) -> Scene:
    """Head limits, initial head, light period and (for a scene with ``maxima()``) true maxima."""
    env = cfg.env
    scene = Scene(
        pan_limits=tuple(env.get("pan_limits", (-90.0, 90.0))),
        tilt_limits=tuple(env.get("tilt_limits", (-45.0, 45.0))),
        initial_head=tuple(env.get("initial_head", (0.0, 0.0))),
    )
    if env.get("delta"):
        scene.light_period = max(2, round(2 * math.pi / abs(float(env.delta))))
    if "LightScene" in str(env.get("_target_", "")):
        import hydra

        built = hydra.utils.instantiate(env)
        if hasattr(built, "maxima"):
            scene.maxima = np.asarray(built.maxima(), dtype=np.float64).reshape(-1, 2)
    return scene


def load_run(folder: Path) -> Run:
    """A run folder with ``trajectory.npz`` and ``.hydra/config.yaml``."""
    folder = Path(folder)
    for needed in ("trajectory.npz", ".hydra/config.yaml"):
        if not (folder / needed).is_file():
            raise SystemExit(f"plot_figures: error: {folder} has no {needed}: not a run folder")
    cfg = OmegaConf.load(folder / ".hydra" / "config.yaml")
    assert isinstance(cfg, DictConfig)
    with np.load(folder / "trajectory.npz") as data:
        trajectory = {key: data[key] for key in data.files}
    return Run(str(cfg.get("name", folder.name)), folder, cfg, trajectory, scene_of(cfg))


def run_preset(name: str, folder: Path, agents: int, seed: int, steps: int | None) -> Run:
    """Runs preset ``name`` in-process into ``folder`` (emptied first), written as the app would."""
    from selfdev_torch.config import compose_config
    from selfdev_torch.run import run

    overrides = [f"experiment={name}", f"agents={agents}", f"seed={seed}"]
    overrides += [f"steps={steps}"] if steps else []
    cfg = compose_config(overrides)
    if folder.exists():
        shutil.rmtree(folder)
    (folder / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")
    (folder / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    print(f"plot_figures: running {' '.join(overrides)} into {folder}", file=sys.stderr, flush=True)
    run(cfg, folder)
    return load_run(folder)


def preset_composes(name: str) -> bool:
    """Whether ``experiment=<name>`` exists and composes (the aibo preset may be absent)."""
    from selfdev_torch.config import compose_config
    from selfdev_torch.types import ConfigError

    try:
        compose_config([f"experiment={name}"])
    except ConfigError:
        return False
    return True


# --- figures --------------------------------------------------------------------------------------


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


def average_figure(run: Run, keys: list[tuple[str, str]], title: str, ylabel: str) -> Figure:
    """Running means (``AVERAGE_WINDOW`` steps, from t = 1) of the drawn agent and of the population mean."""
    figure, (ax,) = new_figure()
    t = np.arange(1, run.steps)
    colours = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:orange"]
    for (key, label), colour in zip(keys, colours, strict=False):
        values = run.trajectory[key][:, 1:]
        ax.plot(
            t,
            running_mean(values[run.agent]),
            color=colour,
            linewidth=1.3,
            label=f"{label}, agent {run.agent}",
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
    a = run.agent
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


def motivation_figure(run: Run) -> Figure:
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
        values = running_mean(run.trajectory[key][run.agent, 1:])
        top.plot(t, values, style, color=colour, linewidth=1.1, label=label)
    values = running_mean(run.trajectory["F"][run.agent, 1:])
    bottom.plot(t, values, color="tab:orange", linewidth=1.1, label="F")
    top.set_ylabel("P, σ", fontsize=9)
    bottom.set_ylabel("F", fontsize=9)
    top.set_title(
        f"Fig. 10: the six motivational variables, agent {run.agent} ({AVERAGE_WINDOW}-step running means)",
        fontsize=9,
    )
    handles, labels = top.get_legend_handles_labels()
    more, names_more = bottom.get_legend_handles_labels()
    figure.legend(
        handles + more, labels + names_more, loc="outside lower center", ncols=6, fontsize=7, frameon=False
    )
    return figure


def map_figure(run: Run, maxima: analysis.Maxima, match: analysis.Match | None) -> Figure:
    """Fig 13: the head's pan-tilt trajectory, the maxima it found (area ~ dwell), the true maxima."""
    figure, (ax,) = new_figure()
    t, a = run.trajectory, run.agent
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


def figures_of(run: Run, extra: dict[str, Any]) -> dict[str, Callable[[], Figure]]:
    """The figures of ``run``'s preset as callables, and what they chose (fig 12's window) in ``extra``."""
    name = run.name
    if name == "predictability":
        return {
            "fig02": lambda: average_figure(run, [("P", "P")], "Fig. 2: predictability P(t)", "P"),
            "fig03": lambda: pan_figure(run, "Fig. 3: h_pan under increase of predictability", others=True),
        }
    if name == "familiarity":
        return {
            "fig04": lambda: average_figure(run, [("F", "F")], "Fig. 4: familiarity F(t)", "F"),
            "fig05": lambda: pan_figure(run, "Fig. 5: h_pan under increase of familiarity", others=True),
        }
    if name == "head_stability":
        keys = [("sigma_hpan", "σ_hpan"), ("sigma_htilt", "σ_htilt")]
        return {
            "fig06": lambda: average_figure(run, keys, "Fig. 6: head stability", "σ"),
            "fig07": lambda: pan_figure(
                run, "Fig. 7: h_pan under maximisation of head stability", others=True
            ),
        }
    if name == "light_stability":
        keys = [("sigma_idpan", "σ_idpan"), ("sigma_idtilt", "σ_idtilt")]
        return {
            "fig08": lambda: average_figure(run, keys, "Fig. 8: light stability", "σ"),
            "fig09": lambda: pan_figure(
                run, "Fig. 9: h_pan under maximisation of light stability", others=True
            ),
        }
    if name == "aibo":
        return scene_figures(run, extra)
    return {}


def scene_figures(run: Run, extra: dict[str, Any]) -> dict[str, Callable[[], Figure]]:
    t = run.trajectory
    maxima = analysis.find_maxima(t["light_pan"][run.agent], t["light_tilt"][run.agent], **MAXIMA)
    true = run.scene.maxima
    match = analysis.match_maxima(maxima.positions, true, TOLERANCE) if true is not None else None
    window = analysis.detail_window(maxima, run.steps)
    pair, switches = analysis.switched_pair(maxima)
    extra["fig12"] = {
        "agent": run.agent,
        "window": list(window),
        "rule": "selfdev_torch.analysis.detail_window: the window holding the most switches "
        "between the two maxima the head switches between most often",
        "pair": list(pair) if pair else None,
        "pair_positions": maxima.positions[list(pair)] if pair else None,
        "switches_between_pair": len(switches),
        "switches_between_pair_in_window": sum(window[0] <= s < window[1] for s in switches),
    }
    extra["fig13"] = {
        "agent": run.agent,
        "found": {"positions": maxima.positions, "dwell": maxima.dwell, "visits": maxima.visits},
        "true": true if true is not None else [],
        "match": match.as_dict() if match is not None else None,
        "find_maxima": MAXIMA,
    }
    detail = f"Fig. 12: detail of fig. 11, steps {window[0]}-{window[1] - 1}"
    return {
        "fig10": lambda: motivation_figure(run),
        "fig11": lambda: pan_figure(
            run, "Fig. 11: head pan and perceived light, robot weighting", maxima=maxima
        ),
        "fig12": lambda: pan_figure(run, detail, window=window, maxima=maxima),
        "fig13": lambda: map_figure(run, maxima, match),
    }


# --- outputs --------------------------------------------------------------------------------------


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

    writer = SummaryWriter(str(run.folder / "tb"))
    try:
        for key, figure in figures.items():
            writer.add_figure(f"figures/{key}", figure, global_step=run.steps, close=False)
    finally:
        writer.close()


def relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(path)


def measurements(runs: list[Run], extra: dict[str, Any], out: Path, argv: list[str]) -> dict[str, Any]:
    """The contents of ``measurements.json``: the runs, every claim with its numbers, fig 12/13 choices."""
    claims = {}
    for run in runs:
        options = {"tolerance": TOLERANCE, **MAXIMA} if run.name == "aibo" else {}
        for claim in analysis.claims(run.name, run.trajectory, run.scene, **options):
            claims[claim.key] = claim.as_dict()
    return {
        "command": "scripts/plot_figures.py " + " ".join(argv),
        "average_window": AVERAGE_WINDOW,
        "runs": {
            run.name: {
                "folder": relative(run.folder, out),
                "agents": run.agents,
                "steps": run.steps,
                "seed": int(run.cfg.get("seed", 0)),
                "figures": list(FIGURES.get(run.name, ())),
                "command": "scripts/plot_figures.py " + " ".join(argv),
            }
            for run in runs
        },
        "claims": claims,
        "figures": analysis.jsonable(extra),
    }


def merged(path: Path, new: dict[str, Any]) -> dict[str, Any]:
    """``new`` over the ``measurements.json`` already at ``path``, preset by preset: the presets
    plotted now replace their runs, claims and figure entries; the others keep theirs."""
    if not path.is_file():
        return new
    old = json.loads(path.read_text())
    replaced = {key for name in new["runs"] for key in FIGURES[name]}
    keep = {name: info for name, info in old.get("runs", {}).items() if name not in new["runs"]}
    claims = {k: c for k, c in old.get("claims", {}).items() if c.get("figure") not in replaced}
    figures = {k: v for k, v in old.get("figures", {}).items() if k not in replaced}
    return {
        "command": new["command"],
        "average_window": new["average_window"],
        "runs": {**keep, **new["runs"]},
        "claims": {**claims, **new["claims"]},
        "figures": {**figures, **new["figures"]},
    }


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument(
        "--runs", nargs="+", type=Path, metavar="DIR", help="run folders to plot instead of running"
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "docs" / "figures", help="output folder (docs/figures)"
    )
    parser.add_argument(
        "--experiments",
        nargs="+",
        choices=list(FIGURES),
        metavar="NAME",
        help=f"presets to plot, of {', '.join(FIGURES)} (default: all available)",
    )
    parser.add_argument("--agents", type=int, default=8, help="agents per run (default 8)")
    parser.add_argument("--agent", type=int, default=0, help="the agent drawn in the figures (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="seed of agent 0 (default 0)")
    parser.add_argument("--steps", type=int, default=None, help="override each preset's steps (quick checks)")
    parser.add_argument(
        "--no-tensorboard", action="store_true", help="do not add the figures to the runs' tb/"
    )
    args = parser.parse_args(argv)
    if args.agents < 1 or (args.steps is not None and args.steps < 2) or args.agent < 0:
        parser.error("--agents must be >= 1, --steps >= 2 and --agent >= 0")
    if not args.runs and args.agent >= args.agents:
        parser.error(f"--agent {args.agent}: the runs have {args.agents} agents (0-{args.agents - 1})")
    return args


def collect_runs(args: argparse.Namespace) -> list[Run]:
    wanted = list(args.experiments or FIGURES)
    if args.runs:
        runs = [load_run(folder) for folder in args.runs]
        unknown = [r.name for r in runs if r.name not in FIGURES]
        if unknown:
            warnings.warn(f"no figures for runs named {unknown}; skipped", stacklevel=1)
        return [r for r in runs if r.name in wanted]
    runs = []
    for name in wanted:
        if not preset_composes(name):
            print(
                f"plot_figures: experiment={name} does not compose; its figures are skipped", file=sys.stderr
            )
            continue
        runs.append(run_preset(name, args.out / "runs" / name, args.agents, args.seed, args.steps))
    return runs


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = collect_runs(args)
    if not runs:
        raise SystemExit("plot_figures: error: no run to plot")
    for run in runs:
        if args.agent >= run.agents:
            raise SystemExit(
                f"plot_figures: error: --agent {args.agent}: {run.folder} has {run.agents} agents"
            )
        run.agent = args.agent
    extra: dict[str, Any] = {}
    for run in runs:
        drawn = {key: make() for key, make in figures_of(run, extra).items()}
        for key, figure in drawn.items():
            save(figure, args.out / f"{key}.png")
            print(args.out / f"{key}.png")
        if not args.no_tensorboard:
            to_tensorboard(run, drawn)
    path = args.out / "measurements.json"
    result = merged(path, measurements(runs, extra, args.out, argv))
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(args.out / "measurements.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
