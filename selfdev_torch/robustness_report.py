"""Writing the robustness report: ``docs/robustness.md``, its figures and ``robustness.json``.

The numbers come from :mod:`selfdev_torch.robustness`; this module only lays them out.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from selfdev_torch.landscape import Landscape
from selfdev_torch.outputs import png_bytes, write_bytes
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
    missed = shortfalls(results)
    if missed:
        lines += ["## Targets not met", "", *missed, ""]
    return "\n".join(lines)


# Why a check still fails, when it does: what the measurements behind the defaults showed
SHORTFALLS = {
    ("head_stability", "stops_near_start"): (
        "The head drifts during its first 50 steps and stops where the drift ends. Early on, a command "
        "that once scored well (σ_h with a window of 2 rewards reversing the last move) is predicted "
        "from its own prototype, while the zero command, never tried, is predicted as the mean of its "
        "neighbours, which are all moves: the agent repeats a small move until it happens to try zero. "
        "Wider tie tolerances (0.0015 and 0.003) made it try zero sooner, 25 of 32 stopping within 15° "
        "over 1000 steps, but then the head keeps twitching once stopped (fig 7's stillness fails); a "
        "stability window of 1, a local linear prototype fit (ridge 0.1, 1; k 10 with ridge 0.01) and "
        "k = 6 gave 12–21 of 32."
    ),
    ("predictability", "not_at_limit"): (
        "With T = 1 the anticipated r_inc is max(P̂(t+1) − P(t), 0): after a step Πs predicted badly "
        "the argmax takes the most predictable command, otherwise every candidate ties at 0 and the "
        "choice is random. The most predictable move is the one the agent knows best, and at a limit "
        "every stay and every move along it leaves h on the same value: over 16 agents with the "
        "candidates clipped (seeds 5000, 6000, 1500 steps) P after a stay at a pan limit was 0.971, "
        "after leaving it 0.957, and away from the limits 0.970 and 0.965. So a surprise sends the "
        "head back to the limit: there it stays on 46% of steps (a random head: 27%), and 2–3° from "
        "it moves on toward it by 0.4°/step (random: 0.1° away). The devices rank right: staying was "
        "truly the best command on 62% of the steps probed at a limit (seed 5004), though a quarter "
        "of the distinct commands. Spreading the grid over the reach (actuation.near_limits: spread) "
        "helps a little; horizons of 2 and 3 leave every agent under 20% at a limit but hold the head "
        "in one region (both_sides 14 and 16 of 32 at 1500 steps, seeds 5000–8000). Random shooting "
        "(actuation=random) leaves 63 of 64 Elman agents (seeds 5000–12000) and 31 of 32 prototype "
        "agents under 20% at a limit, but both_sides falls (51/64, 26/32): whatever frees the head "
        "weakens the pull that also brings it back toward zero, and the head random-walks."
    ),
    ("predictability", "both_sides"): (
        "A head that leaves the limits random-walks. Away from zero the argmax steps (the most "
        "predictable command) move it outward by 0.06–0.08° a step on average and the tied steps (a "
        "random choice) inward by 0.13°, so no mean pull brings it back (docs/comparison/"
        "online_training.md), and a random walk from zero spends under 10% or over 90% of its time on "
        "one side in about 40% of runs (the arcsine law; a random head, epsilon 1: 19 of 32 both sides "
        "over 1500 steps, seeds 5000–8000)."
    ),
    ("familiarity", "covers_pan_range"): (
        "Seeking increases of F rewards repeating a recent transition, and a constant command repeats "
        "one discretised transition while the head crosses a bin, so the head sweeps one way until a "
        "limit. There no command pushes any more, but standing still repeats one transition exactly, "
        "and a move away makes F fall, then rise again on the way back: the limits stay the most "
        "familiar places, and coverage stops growing after the first sweeps."
    ),
    ("familiarity", "not_at_limit"): (
        "The same pull as covers_pan_range: the limits stay the most familiar places, so every agent "
        "spends over a fifth of the second half pressed on one."
    ),
    ("aibo", "not_at_limit"): (
        "Pressed on a limit, the head keeps the brightest point still in the image (often at its "
        "edge), so light stability, predictability and familiarity are all high there, whatever the "
        "command; the clipping removes the push, not the appeal of the place."
    ),
}


def shortfalls(results: dict[str, dict[str, Any]]) -> list[str]:
    """The failing checks, each with what we learnt of why (:data:`SHORTFALLS`) where we know."""
    lines = []
    for name, result in results.items():
        for key, check in result["checks"].items():
            if not check["holds"]:
                why = SHORTFALLS.get((name, key), "")
                lines.append(f"- **{name} `{key}`**: {check['passed']}/{check['agents']} agents. {why}")
    return lines


def explanation(where: dict[str, Any], before: dict[str, Any], after: dict[str, Any]) -> str:
    """The report's account of why the limits attracted, from :func:`landscape.explain`'s numbers."""
    probed = f"every 15th of the last {15 * before['probed']} steps"
    b, a = before, after
    held = f"Πmotiv's memory held {b['memory_near_at_limit']:.1f} prototypes near the agent's state at a "
    held += f"limit, with {b['commands_near_at_limit']:.1f} distinct commands"
    ranking = (
        f"the chosen command was the truly best on {_pct(b['chosen_is_best'])} of the probed steps, and the "
        f"rank correlation of predicted and true rewards at a limit was {b['rank_correlation_at_limit']:.2f}."
    )
    if b["commands_near_at_limit"] <= 3:
        memory = (
            f"- {held}: once the memory is full, each new pair replaces its nearest prototype, which at a "
            "limit is the one the last push left. Every other command is predicted from prototypes learnt "
            f"elsewhere, so the push, the only command with experience behind it, keeps winning: {ranking}"
        )
    else:
        memory = f"- {held}, so here the memory was not narrowed to the push; {ranking}"
    if b["best_pushes_at_limit"] >= 0.5:
        verdict = (
            "pushing is not only a misprediction. A push leaves the head still, so whatever the light "
            "does, the transition is the one just seen: stable, predictable and familiar."
        )
    else:
        verdict = (
            "pushing was mostly a misprediction: moving along or away from the limit would have "
            "brought more, but the devices rated the push highest."
        )
    if a["at_limit"]:
        after_limit = (
            f"no candidate can push ({_pct(a['chosen_pushes_at_limit'])} of choices at a limit pushed). "
            f"The memory held {a['memory_near_at_limit']:.1f} prototypes with "
            f"{a['commands_near_at_limit']:.1f} distinct commands near the state at a limit."
        )
    else:
        after_limit = "the same agent kept away from the limits."
    return "\n".join(
        [
            f"{where['preset']}, seed {where['seed']} run alone (agent {where['agent']} of the population "
            f"above), with `{where['overrides']}` (before) and with the defaults (after). At {probed}, "
            "each of the 49 candidates got the reward the devices anticipate and the reward the command "
            "would really bring: copies of the environment and the motivation stepped with it, P from "
            "the error Πs would make on the outcome "
            "(`selfdev_torch.landscape`).",
            "",
            f"- **Before**, the head was at a limit on {b['at_limit']} of the {b['probed']} probed "
            f"steps. There the chosen command pushed into the limit on {_pct(b['chosen_pushes_at_limit'])} "
            f"of them, and the truly best command did on {_pct(b['best_pushes_at_limit'])}: {verdict}",
            memory,
            f"- **After** (candidates clipped to the head's reach, counted once; the memory a ring of the "
            f"last 1000 pairs), the head was at a limit on {a['at_limit']} of the {a['probed']} probed "
            f"steps: {after_limit}",
        ]
    )


def _pct(value: float) -> str:
    return "n/a" if value != value else f"{value:.0%}"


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
        ax.set_xticks([0, 1, 2, 3], ["after", "before", "after", "before"], fontsize=7)
        ax.set_xlabel("time at a limit (•)    pan coverage (×)", fontsize=7)
        ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    return png_bytes(fig)


def why_figure(trajectory: dict[str, np.ndarray], found: list[Landscape], title: str) -> bytes:
    """The stuck agent's pan over time, and predicted vs true anticipated rewards at probed steps."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.8), dpi=110)
    left, middle, right = fig.subplots(1, 3)
    left.plot(trajectory["h_pan"][0], lw=0.8, label="h_pan")
    left.plot(trajectory["h_tilt"][0], lw=0.8, label="h_tilt")
    for landscape in found:
        left.axvline(landscape.step, color="grey", lw=0.5)
    fig.suptitle(title, fontsize=8)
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
            f"step {landscape.step}, head ({landscape.head[0]:.0f}°, {landscape.head[1]:.0f}°)\n"
            f"{landscape.tied} tied, {landscape.memory_near} Πmotiv prototypes near",
            fontsize=7,
        )
        ax.legend(fontsize=7)
    fig.tight_layout()
    return png_bytes(fig)


__all__ = ["COVERAGE_STEPS", "figure", "markdown", "why_figure", "write_bytes"]
