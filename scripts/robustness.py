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
import json
import shlex
import sys
from pathlib import Path

from selfdev_torch import landscape, robustness, robustness_report
from selfdev_torch.outputs import machine, save_json

EXPLAIN_FALLBACK = ("predictability", 0)  # explained when no light_stability agent lost the light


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
    parser.add_argument(
        "--from-json",
        type=Path,
        help="redraw the report from this robustness.json (runs only the explanation)",
    )
    args = parser.parse_args(argv)
    if args.agents < 1 or (args.steps is not None and args.steps < 10):
        parser.error("--agents must be >= 1 and --steps >= 10")
    if args.from_json:
        report = json.loads(args.from_json.read_text())
        meta, results, baseline = report["meta"], report["results"], report["baseline"]
        return _write(args.out, meta, results, baseline)
    baseline_overrides = tuple(shlex.split(args.baseline))
    results, baseline = {}, {}
    for name in args.presets:
        steps = args.steps or robustness.PRESETS[name]
        results[name] = _evaluate(name, steps, args.agents, args.seed, ())
        if baseline_overrides:
            baseline[name] = _evaluate(name, steps, args.agents, args.seed, baseline_overrides)
        print(
            f"{name}: "
            + ", ".join(f"{k} {c['passed']}/{c['agents']}" for k, c in results[name]["checks"].items())
        )
    meta = {
        "command": "python scripts/robustness.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "agents": args.agents,
        "seed": args.seed,
        "baseline_label": " ".join(baseline_overrides),
        **machine(),
    }
    return _write(args.out, meta, results, baseline)


def _write(out: Path, meta: dict, results: dict, baseline: dict) -> int:
    """The explanation's runs, then robustness.md, robustness.json and the two figures."""
    overrides = tuple(shlex.split(meta["baseline_label"]))
    explanation, why = _explain(baseline, overrides, meta["seed"])
    out.mkdir(parents=True, exist_ok=True)
    figure = robustness_report.figure(results, baseline or None)
    robustness_report.write_bytes(out / "figures" / "robustness.png", figure)
    robustness_report.write_bytes(out / "figures" / "robustness_why.png", why)
    save_json(out / "robustness.json", {"meta": meta, "results": results, "baseline": baseline})
    text = robustness_report.markdown(results, baseline or None, meta, explanation)
    robustness_report.write_bytes(out / "robustness.md", text.encode())
    print(f"wrote {out / 'robustness.md'}")
    return 0


def _evaluate(name: str, steps: int, agents: int, seed: int, overrides: tuple[str, ...]) -> dict:
    trajectory, scene = robustness.run_population(name, steps, agents, seed, overrides)
    return robustness.evaluate(name, trajectory, scene).as_dict()


def _explain(baseline: dict, overrides: tuple[str, ...], seed: int) -> tuple[str, bytes]:
    """One agent that lost the light under the 'before' overrides, probed over the end of its run
    under those overrides and under the defaults; the report's explanation and figure."""
    name, agent = EXPLAIN_FALLBACK
    checks = baseline.get("light_stability", {}).get("checks", {})
    for key in ("never_lost_for_good", "tracks"):
        if checks.get(key, {}).get("failing_agents"):
            name, agent = "light_stability", checks[key]["failing_agents"][0]
            break
    steps = baseline.get(name, {}).get("steps", robustness.PRESETS[name])
    probe = list(range(max(0, steps - 600), steps, 15))
    before_t, before = landscape.landscapes(name, seed + agent, steps, probe, overrides)
    _, after = landscape.landscapes(name, seed + agent, steps, probe)
    where = {"preset": name, "seed": seed + agent, "agent": agent, "overrides": " ".join(overrides)}
    text = robustness_report.explanation(where, landscape.explain(before), landscape.explain(after))
    title = f"{name}, seed {seed + agent} alone (agent {agent}), {where['overrides'] or 'defaults'}"
    return text, robustness_report.why_figure(before_t, before, title)


if __name__ == "__main__":
    sys.exit(main())
