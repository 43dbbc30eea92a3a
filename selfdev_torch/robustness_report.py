"""Writing the robustness report: ``docs/robustness.md``, its figures and ``robustness.json``.

The numbers come from :mod:`selfdev_torch.robustness`; this module only lays them out.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from selfdev_torch.landscape import Landscape
from selfdev_torch.outputs import write_atomic
from selfdev_torch.robustness import COVERAGE_STEPS, figures_line, summary_rows

HEADER = (
    "| check | criterion | agents passing | share [95% interval] | target | verdict |\n"
    "|---|---|---|---|---|---|"
)


def markdown(
    results: dict[str, dict[str, Any]],
    baseline: dict[str, dict[str, Any]] | None,
    meta: dict[str, Any],
    explanation: str,
) -> str:
    """The report's text: one section per preset, the baseline beside it, then the explanation."""
    lines = [
        "# Robustness of the behaviours over seeds and long runs",
        "",
        f"Made by `{meta['command']}`: each preset runs as one population of {meta['agents']} agents "
        f"(seeds {meta['seed']}–{meta['seed'] + meta['agents'] - 1}, which the tests do not use), for the "
        "steps given per preset. A share is the fraction of agents for which the check holds, with a "
        f"Wilson 95% interval. The head is *at a limit* within 1° of a pan or tilt limit."
        f" {meta.get('note', '')}",
        "",
        "![robustness](figures/robustness.png)",
        "",
    ]
    for name, result in results.items():
        lines += [
            f"## {name} ({result['steps']} steps)",
            "",
            HEADER,
            *summary_rows(result),
            "",
            figures_line(result),
            "",
        ]
        if baseline and name in baseline:
            lines += [
                f"Before ({meta['baseline_label']}):",
                "",
                HEADER,
                *summary_rows(baseline[name]),
                "",
                figures_line(baseline[name]),
                "",
            ]
    lines += ["## Why the limits attracted", "", explanation, "", "![why](figures/robustness_why.png)", ""]
    return "\n".join(lines)


def figure(results: dict[str, dict[str, Any]], baseline: dict[str, dict[str, Any]] | None) -> bytes:
    """One panel per preset: per-agent time at a limit (and coverage for the exploring ones)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    names = list(results)
    fig = Figure(figsize=(3.2 * len(names), 3.2), dpi=110)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names, strict=True):
        series = [("after", results[name])] + (
            [("before", baseline[name])] if baseline and name in baseline else []
        )
        for offset, (label, result) in enumerate(series):
            per_agent = result["per_agent"]
            values = np.asarray(per_agent["limit_share_second_half"], dtype=float)
            ax.scatter(
                np.full(values.shape, offset) + np.linspace(-0.2, 0.2, len(values)),
                values,
                s=8,
                label=f"{label}: at a limit (2nd half)",
            )
            key = f"pan_coverage_by_{result['steps']}"
            if key in per_agent:
                cover = np.asarray(per_agent[key], dtype=float)
                ax.scatter(
                    np.full(cover.shape, offset + 2) + np.linspace(-0.2, 0.2, len(cover)),
                    cover,
                    s=8,
                    marker="x",
                    label=f"{label}: pan coverage",
                )
        ax.axhline(0.2, color="grey", lw=0.8, ls="--")
        ax.set_title(name, fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xticks([])
        ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    return _png(fig)


def why_figure(trajectory: dict[str, np.ndarray], found: list[Landscape], title: str) -> bytes:
    """The stuck agent's pan over time, and predicted vs true anticipated rewards at probed steps."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.4), dpi=110)
    left, middle, right = fig.subplots(1, 3)
    left.plot(trajectory["h_pan"][0], lw=0.8, label="h_pan")
    left.plot(trajectory["h_tilt"][0], lw=0.8, label="h_tilt")
    for landscape in found:
        left.axvline(landscape.step, color="grey", lw=0.5)
    left.set_title(title, fontsize=8)
    left.set_xlabel("step")
    left.legend(fontsize=7)
    for ax, landscape in zip((middle, right), (found[0], found[-1]), strict=True):
        ax.scatter(landscape.true, landscape.predicted, s=10)
        ax.scatter(
            landscape.true[landscape.chosen],
            landscape.predicted[landscape.chosen],
            s=40,
            facecolors="none",
            edgecolors="red",
            label="chosen",
        )
        best = int(np.argmax(landscape.true))
        ax.scatter(
            landscape.true[best],
            landscape.predicted[best],
            s=40,
            marker="s",
            facecolors="none",
            edgecolors="green",
            label="truly best",
        )
        ax.set_xlabel("true reward")
        ax.set_ylabel("predicted reward")
        ax.set_title(
            f"step {landscape.step}, head ({landscape.head[0]:.0f}°, {landscape.head[1]:.0f}°): "
            f"{landscape.tied} tied, {landscape.memory_near} Πmotiv prototypes near",
            fontsize=7,
        )
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def _png(fig: Any) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda f: f.write(data))


__all__ = ["COVERAGE_STEPS", "figure", "markdown", "why_figure", "write_bytes"]
