"""The closed-loop comparison's outputs (``scripts/compare_predictors.py``): comparison.csv,
curves.csv, comparison.md and comparison.png, from the groups of :mod:`selfdev_torch.comparison`.
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from selfdev_torch.comparison import DEVICE_NAMES, Group, markdown_table, number, statistics, with_ci
from selfdev_torch.outputs import write_atomic
from selfdev_torch.predictors.base import DEVICES
from selfdev_torch.stats import mean_ci, running_mean
from selfdev_torch.types import MOTIVATION

MOTIV_HEADERS = {
    "P": "P",
    "F": "F",
    "sigma_idpan": "σ_idpan",
    "sigma_idtilt": "σ_idtilt",
    "sigma_hpan": "σ_hpan",
    "sigma_htilt": "σ_htilt",
}


CSV_COLUMNS = ["experiment", "predictor", "overrides", "device", "seeds", "steps"]
CSV_COLUMNS += ["final_error", "final_error_ci", "auc", "auc_ci"]
CSV_COLUMNS += [c for key in MOTIVATION for c in (key, f"{key}_ci")] + ["agent_steps_per_s"]


def pair_text(mean_and_ci: tuple[float, float], decimals: int = 4) -> str:
    """``with_ci`` of a ``(mean, ci)`` pair."""
    return with_ci(float(mean_and_ci[0]), float(mean_and_ci[1]), decimals)


def csv_text(header: list[str], rows) -> bytes:
    text = io.StringIO(newline="")
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([number(v) if isinstance(v, float) else v for v in row])
    return text.getvalue().encode()


def comparison_rows(groups: list[Group], stats: list[dict]):
    for group, stat in zip(groups, stats, strict=True):
        motivation = [float(v) for key in MOTIVATION for v in stat["motivation"][key]]
        for device in DEVICES:
            d = stat["devices"][device]
            errors = [float(d["final"][0]), float(d["final"][1]), float(d["auc"][0]), float(d["auc"][1])]
            head = [group.experiment, group.predictor, group.setting, device, stat["seeds"], group.steps]
            yield [*head, *errors, *motivation, float(stat["agent_steps_per_s"])]


def curve_rows(groups: list[Group]):
    for group in groups:
        for device in DEVICES:
            mean, ci = mean_ci(group.array(f"error_{device}")[:, 1:])
            for t in range(len(mean)):
                yield [group.experiment, group.predictor, group.setting, device, t + 1, mean[t], ci[t]]


def markdown(groups: list[Group], stats: list[dict], failed: list[str]) -> str:
    show = any(g.setting for g in groups)
    first = ["experiment", "predictor", *(["overrides"] if show else [])]

    def head(g: Group) -> list[str]:
        return [g.experiment, g.predictor, *([g.setting] if show else [])]

    errors = markdown_table(
        [*first, "device", "seeds", "steps", "final error", "AUC"],
        (
            [*head(g), DEVICE_NAMES[d], str(s["seeds"]), str(g.steps)]
            + [pair_text(s["devices"][d]["final"]), pair_text(s["devices"][d]["auc"], 2)]
            for g, s in zip(groups, stats, strict=True)
            for d in DEVICES
        ),
    )
    motivation = markdown_table(
        [*first, "seeds", *MOTIV_HEADERS.values(), "agent-steps/s"],
        (
            [*head(g), s["seeds"], *(pair_text(s["motivation"][k], 3) for k in MOTIV_HEADERS)]
            + [f"{s['agent_steps_per_s']:,.0f}"]
            for g, s in zip(groups, stats, strict=True)
        ),
    )
    note = (
        "Mean ± 95% CI over seeds (t-based; no ± for one seed). Final: mean over the last 10% of "
        "the steps (max(1, T // 10)). AUC: trapezoidal area under the error curve over steps "
        "1 … T−1 (error × steps). Errors are mean absolute errors in normalised units.\n"
    )
    text = f"# Predictor comparison\n\n{note}\n## Prediction error\n\n{errors}\n"
    text += f"## Final motivation and speed\n\n{motivation}"
    if failed:
        text += "\n## Failed or incomplete runs (not complete, or no trajectory.npz or metrics.json)\n\n"
        text += "".join(f"- {line}\n" for line in failed)
    return text


def plot(groups: list[Group], path: Path, smooth: int | None, yscale: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    experiments = sorted({g.experiment for g in groups})
    lines = sorted({(g.predictor, g.setting) for g in groups})
    colours = plt.get_cmap("tab10" if len(lines) <= 10 else "tab20")
    alpha = 0.2 if len(lines) <= 3 else 0.08  # many bands: fainter, so the lines stay readable
    titles = {
        "m": r"$\Pi_\mathrm{m}$: M(t) from SM(t−1)",
        "s": r"$\Pi_\mathrm{s}$: S(t) from SM(t−1)",
        "motiv": r"$\Pi_\mathrm{motiv}$: Motiv(t) from SM(t−1)",
    }
    rc: dict[str, Any] = {"font.size": 7, "axes.titlesize": 7.5, "legend.fontsize": 7, "lines.linewidth": 1}
    windows = set()
    means: dict[tuple[int, int], list[np.ndarray]] = defaultdict(list)  # the lines of each panel
    with plt.rc_context(rc):  # type: ignore[arg-type]  # the stubs want literal keys
        fig, axes = plt.subplots(
            len(experiments), 3, figsize=(7.0, 0.5 + 1.75 * len(experiments)), squeeze=False
        )
        for group in groups:
            row = experiments.index(group.experiment)
            index = lines.index((group.predictor, group.setting))
            window = smooth or max(1, group.steps // 100)
            windows.add(window)
            label = group.predictor + (f" ({group.setting})" if group.setting else "")
            for col, device in enumerate(DEVICES):
                errors = running_mean(group.array(f"error_{device}")[:, 1:], window)
                mean, ci = mean_ci(errors)
                steps = np.arange(1, group.steps)
                ax = axes[row, col]
                ax.plot(steps, mean, color=colours(index), label=label)
                means[row, col].append(mean)
                ax.fill_between(steps, mean - ci, mean + ci, color=colours(index), alpha=alpha, lw=0)
        smoothing = " (smoothed)" if len(windows) > 1 else ""
        if windows == {window} and window > 1:
            smoothing = f" (moving mean over {window} steps)"
        for row, experiment in enumerate(experiments):
            for col, device in enumerate(DEVICES):
                ax = axes[row, col]
                ax.set_yscale(yscale)
                ax.set_ylim(*_limits(means[row, col], yscale))  # from the lines: bands may be wide
                ax.grid(True, which="major", alpha=0.3, lw=0.5)
                if row == 0:
                    ax.set_title(titles[device])
                if col == 0:
                    ax.set_ylabel(f"{experiment}\nprediction error")
                if row == len(experiments) - 1:
                    ax.set_xlabel(f"time step t{smoothing if col == 1 else ''}")
        handles, labels = axes[0, 0].get_legend_handles_labels()
        for ax in axes.flat:  # every line, each once, in a fixed order
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        order = sorted(range(len(labels)), key=lambda i: labels[i])
        height = fig.get_figheight()
        fig.legend(
            [handles[i] for i in order],
            [labels[i] for i in order],
            loc="upper center",
            ncol=min(len(labels), 4),
            frameon=False,
            title="mean over seeds, 95% CI band",
        )
        legend_rows = (len(labels) + 3) // 4
        fig.tight_layout(rect=(0, 0, 1, 1 - (0.3 + 0.14 * legend_rows) / height))
        write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=120))
        plt.close(fig)


def _limits(lines: list[np.ndarray], yscale: str) -> tuple[float, float]:
    values = np.concatenate(lines) if lines else np.array([1.0])
    values = values[np.isfinite(values)]
    if yscale == "log":
        positive = values[values > 0]
        if len(positive) == 0:
            return 1e-3, 1.0
        top = float(positive.max())
        low = max(float(np.percentile(positive, 1)), top * 1e-4)  # no lone dips; 4 decades at most
        return low / 1.5, top * 1.5
    top = float(values.max()) if len(values) else 1.0
    return 0.0, top * 1.1 if top > 0 else 1.0


def write_outputs(out: Path, groups: list[Group], failed: list[str], smooth: int | None, yscale: str) -> str:
    stats = [statistics(g) for g in groups]
    out.mkdir(parents=True, exist_ok=True)
    rows = comparison_rows(groups, stats)
    write_atomic(out / "comparison.csv", lambda f: f.write(csv_text(CSV_COLUMNS, rows)))
    curve_header = ["experiment", "predictor", "overrides", "device", "step", "mean", "ci"]
    write_atomic(out / "curves.csv", lambda f: f.write(csv_text(curve_header, curve_rows(groups))))
    text = markdown(groups, stats, failed)
    write_atomic(out / "comparison.md", lambda f: f.write(text.encode()))
    plot(groups, out / "comparison.png", smooth, yscale)
    return text
