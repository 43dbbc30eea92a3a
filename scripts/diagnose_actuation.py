"""Anticipated reward over the candidate grid, predicted against true, and the argmax regret.

Runs one population with the given Hydra overrides and, every --every steps, scores each
candidate command twice: the reward the agent's devices anticipate (eq 15) and the reward the
command would really bring one step later (selfdev_torch.diagnostics). With --probe, a second
set of devices learns the same agent's stream without acting, and is scored the same way:

    python scripts/diagnose_actuation.py experiment=light_stability predictor=elman
    python scripts/diagnose_actuation.py experiment=light_stability predictor=prototype \\
        --probe predictor=elman predictor.hidden=24 --at 50 300 1000

Outputs, in --out: diagnostics.png (top rows: true and anticipated reward over the grid for
agent --agent at each --at step, each shifted so its best candidate is 0; bottom: the argmax
regret over time, mean over agents with a 95% CI band), diagnostics.npz (steps, commands,
true, driver, probe (K, A, N) and regret_<driver|probe> (K, A)) and summary.json (mean regret
and the share of steps with zero regret, per agent, over the second half).
Exit status: 0; 2 for a wrong argument or config value (nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from selfdev_torch.config import compose_config  # noqa: E402
from selfdev_torch.diagnostics import Record, probe_run  # noqa: E402
from selfdev_torch.outputs import save_json  # noqa: E402
from selfdev_torch.types import ConfigError  # noqa: E402


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("overrides", nargs="*", help="Hydra overrides of the driving run (as selfdev-run takes)")
    p.add_argument("--probe", nargs="+", default=None, metavar="OVERRIDE", help="the probe's overrides")
    p.add_argument("--steps", type=int, default=None, help="time steps (default: the config's)")
    p.add_argument("--every", type=int, default=10, help="steps between checks (default 10)")
    p.add_argument("--at", type=int, nargs="+", default=None, help="steps whose landscapes are drawn")
    p.add_argument("--agent", type=int, default=0, help="agent whose landscapes are drawn (default 0)")
    p.add_argument("--out", type=Path, default=Path("outputs/diagnostics"), help="output folder")
    args = p.parse_args(argv)
    if args.every < 1 or (args.steps is not None and args.steps < 1):
        p.error("--every and --steps must be >= 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    torch.set_num_threads(1)
    try:
        cfg = compose_config(args.overrides)
        probe = None if args.probe is None else compose_config(args.overrides + args.probe)
        steps = args.steps or cfg.steps
        if not 0 <= args.agent < cfg.agents:
            raise ConfigError("--agent", f"must be in [0, {cfg.agents - 1}], got {args.agent}")
        record = probe_run(cfg, steps, args.every, probe)
    except ConfigError as error:
        print(f"diagnose_actuation.py: error: {error}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    save(record, args.out)
    at = args.at or [int(s) for s in np.linspace(0, record.steps[-1], 4)]
    figure(record, at, args.agent, args.out / "diagnostics.png")
    print(f"outputs: {args.out}")
    return 0


def save(record: Record, out: Path) -> None:
    arrays = {"steps": record.steps, "commands": record.commands, "true": record.true}
    arrays["driver"] = record.driver
    if record.probe is not None:
        arrays["probe"] = record.probe
    arrays.update({f"regret_{k}": v for k, v in record.regret.items()})
    tmp = out / "diagnostics.tmp.npz"
    np.savez(tmp, **arrays)
    tmp.replace(out / "diagnostics.npz")
    half = record.steps >= record.steps[-1] / 2
    summary = {
        name: {
            "mean_regret": regret[half].mean(0).tolist(),
            "zero_regret_share": (regret[half] <= 1e-9).mean(0).tolist(),
        }
        for name, regret in record.regret.items()
    }
    save_json(out / "summary.json", summary)


def figure(record: Record, at: list[int], agent: int, path: Path) -> None:
    rows = [("true", record.true), ("anticipated (driver)", record.driver)]
    if record.probe is not None:
        rows.append(("anticipated (probe)", record.probe))
    size = (3 * len(at), 2.6 * (len(rows) + 1))
    fig, axes = plt.subplots(len(rows) + 1, len(at), figsize=size, squeeze=False)
    side = int(round(np.sqrt(record.true.shape[-1])))
    for j, step in enumerate(at):
        k = int(np.argmin(np.abs(record.steps - step)))
        for i, (label, values) in enumerate(rows):
            ax = axes[i, j]
            v = values[k, agent]
            if record.commands.ndim == 2 and side * side == v.size:  # a grid: pan rows, tilt columns
                image = ax.imshow((v - v.max()).reshape(side, side).T, origin="lower", cmap="viridis")
                ax.set_xlabel("pan command (index)")
                ax.set_ylabel("tilt command (index)")
            else:
                image = ax.scatter(*record.commands[k, agent].T, c=v - v.max(), cmap="viridis")
            fig.colorbar(image, ax=ax, shrink=0.8)
            ax.set_title(f"{label}, t={record.steps[k]}", fontsize=8)
    bottom = plt.subplot2grid((len(rows) + 1, len(at)), (len(rows), 0), colspan=len(at), fig=fig)
    for ax in axes[-1]:
        ax.remove()
    for name, regret in record.regret.items():
        mean = regret.mean(1)
        ci = 1.96 * regret.std(1) / np.sqrt(regret.shape[1])
        bottom.plot(record.steps, mean, label=name)
        bottom.fill_between(record.steps, mean - ci, mean + ci, alpha=0.3)
    bottom.set_xlabel("step")
    bottom.set_ylabel("argmax regret")
    bottom.legend()
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
