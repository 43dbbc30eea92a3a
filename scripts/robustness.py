"""The robustness report: every preset as one population over many seeds and a long run.

    .venv/bin/python scripts/robustness.py                       # 32 agents, docs/robustness.md
    .venv/bin/python scripts/robustness.py --agents 8 --presets light_stability --out /tmp/rob
    .venv/bin/python scripts/robustness.py --baseline "actuation.reachable=false predictor.replace=nearest"

Each preset runs as one population (seeds ``--seed``…) for its steps (3000, familiarity 5000).
Writes ``<out>/robustness.md``, ``<out>/robustness.json`` (the numbers and verdicts the slow test
asserts) and ``<out>/figures/robustness.png`` and ``robustness_why.png``. ``--baseline``
overrides also run every preset under the given overrides, shown as "before" beside each table.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from selfdev_torch import landscape, robustness, robustness_report
from selfdev_torch.outputs import save_json

EXPLAIN_PRESET, EXPLAIN_STEPS = "predictability", 400


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=32, help="agents per population (default 32)")
    parser.add_argument("--seed", type=int, default=1000, help="seed of agent 0 (default 1000)")
    parser.add_argument(
        "--presets", nargs="+", default=list(robustness.PRESETS), choices=list(robustness.PRESETS)
    )
    parser.add_argument("--steps", type=int, help="steps for every preset instead of its own")
    parser.add_argument("--baseline", default="", help="overrides of the 'before' runs, space-separated")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder (default docs/)")
    args = parser.parse_args(argv)
    if args.agents < 1 or (args.steps is not None and args.steps < 10):
        parser.error("--agents must be >= 1 and --steps >= 10")
    baseline_overrides = tuple(shlex.split(args.baseline))
    results, baseline = {}, {}
    for name in args.presets:
        preset = robustness.PRESETS[name]
        if args.steps:
            preset = robustness.Preset(name, args.steps, preset.overrides)
        results[name] = _evaluate(preset, args.agents, args.seed, ())
        if baseline_overrides:
            baseline[name] = _evaluate(preset, args.agents, args.seed, baseline_overrides)
        print(
            f"{name}: "
            + ", ".join(f"{k} {c['passed']}/{c['agents']}" for k, c in results[name]["checks"].items())
        )
    explanation, why = _explain(baseline_overrides, args.seed)
    meta = {
        "command": "python scripts/robustness.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "agents": args.agents,
        "seed": args.seed,
        "baseline_label": " ".join(baseline_overrides),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    figure = robustness_report.figure(results, baseline or None)
    robustness_report.write_bytes(args.out / "figures" / "robustness.png", figure)
    robustness_report.write_bytes(args.out / "figures" / "robustness_why.png", why)
    save_json(args.out / "robustness.json", {"meta": meta, "results": results, "baseline": baseline})
    text = robustness_report.markdown(results, baseline or None, meta, explanation)
    robustness_report.write_bytes(args.out / "robustness.md", text.encode())
    print(f"wrote {args.out / 'robustness.md'}")
    return 0


def _evaluate(preset: robustness.Preset, agents: int, seed: int, overrides: tuple[str, ...]) -> dict:
    trajectory, scene = robustness.run_population(preset, agents, seed, overrides)
    return robustness.evaluate(preset.name, trajectory, scene).as_dict()


def _explain(overrides: tuple[str, ...], seed: int) -> tuple[str, bytes]:
    """The landscapes of one agent of the explained preset, under the 'before' overrides."""
    probe = list(range(0, EXPLAIN_STEPS, 10))
    trajectory, found = landscape.landscapes(EXPLAIN_PRESET, seed, EXPLAIN_STEPS, probe, overrides)
    text = landscape.explain(found)
    title = f"{EXPLAIN_PRESET}, seed {seed}, {' '.join(overrides) or 'defaults'}"
    return text, robustness_report.why_figure(trajectory, found, title)


if __name__ == "__main__":
    sys.exit(main())
