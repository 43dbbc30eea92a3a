"""The paper's figures 2–13, redrawn from runs of the presets, with the numbers behind REPRODUCTION.md.

    .venv/bin/python scripts/plot_figures.py --out docs/figures           # runs the presets itself
    .venv/bin/python scripts/plot_figures.py --runs outputs/aibo/<date_time> outputs/familiarity/<...>
    .venv/bin/python scripts/plot_figures.py --steps 60 --agents 1 --experiments light_stability

Without ``--runs`` it runs each needed preset in-process (``selfdev_torch.run.run`` on
``compose_config(["experiment=<name>", "agents=…", "seed=…"])``) into ``<out>/runs/<name>/``,
a run folder like the app's (``trajectory.npz``, ``metrics.json``, ``tb/``, ``.hydra/``).
``--runs`` takes such folders instead (``selfdev_torch.load_run``) and matches each to its
preset by the config's ``name``.

Which figures and claims belong to which preset is the registry ``selfdev_torch.experiments``;
the figures are drawn by ``selfdev_torch.figures``, one PNG ``<out>/figNN.png`` each and an image
``figures/figNN`` in the run's ``tb/``. ``<out>/measurements.json`` holds every claim's numbers,
criterion and verdict (``selfdev_torch.measurements``), updated preset by preset.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from omegaconf import OmegaConf

from selfdev_torch import figures, load_run, measurements
from selfdev_torch.experiments import EXPERIMENTS
from selfdev_torch.runs import NotARunError, Run

ROOT = Path(__file__).resolve().parent.parent


def warn(message: str) -> None:
    print(f"plot_figures: warning: {message}", file=sys.stderr)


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
        choices=list(EXPERIMENTS),
        metavar="NAME",
        help=f"presets to plot, of {', '.join(EXPERIMENTS)} (default: all available)",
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


def loaded_runs(folders: list[Path], wanted: list[str]) -> list[Run]:
    """The run folders given, one per preset: a later folder of the same preset replaces an earlier one."""
    by_name: dict[str, Run] = {}
    for folder in folders:
        try:
            run = load_run(folder)
        except NotARunError as error:
            raise SystemExit(f"plot_figures: error: {error}") from None
        if run.name not in EXPERIMENTS:
            warn(f"{folder}: no figures for runs named {run.name!r}; skipped")
        elif run.name in by_name:
            warn(f"{folder} and {by_name[run.name].folder} are both {run.name} runs; plotting only {folder}")
            by_name[run.name] = run
        else:
            by_name[run.name] = run
    return [run for name, run in by_name.items() if name in wanted]


def collect_runs(args: argparse.Namespace) -> list[Run]:
    wanted = list(args.experiments or EXPERIMENTS)
    if args.runs:
        return loaded_runs(args.runs, wanted)
    runs = []
    for name in wanted:
        if not preset_composes(name):
            warn(f"experiment={name} does not compose; its figures are skipped")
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
    extra: dict = {}
    for run in runs:
        drawn = {key: make() for key, make in figures.figures_of(run, args.agent, extra).items()}
        for key, figure in drawn.items():
            figures.save(figure, args.out / f"{key}.png")
            print(args.out / f"{key}.png")
        if not args.no_tensorboard:
            figures.to_tensorboard(run, drawn)
    command = "scripts/plot_figures.py " + " ".join(argv)
    path = args.out / "measurements.json"
    measurements.write(path, measurements.measurements(runs, extra, args.out, command))
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
