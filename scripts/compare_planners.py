"""The grid against the cross-entropy method (actuation=cem) on the paper's four presets.

    .venv/bin/python scripts/compare_planners.py                       # 16 agents, docs/planners.md
    .venv/bin/python scripts/compare_planners.py --agents 4 --steps 200 --out /tmp/planners
    .venv/bin/python scripts/compare_planners.py --from-json docs/planners.json   # redraw only

Each preset runs as one population per planner (seeds --seed...) for its robustness length
(3000 steps, familiarity 5000) unless --steps; see selfdev_torch/planners.py. Writes
<out>/planners.md and <out>/planners.json (the numbers the slow test checks), each atomically.
Exit status: 0; 2 for a wrong argument (one line, nothing written).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
from pathlib import Path

import torch

from selfdev_torch import planners
from selfdev_torch.config import compose_config
from selfdev_torch.outputs import machine, save_json, write_atomic


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=16, help="agents per population (default 16)")
    p.add_argument("--seed", type=int, default=1000, help="seed of agent 0 (default 1000)")
    p.add_argument("--presets", nargs="+", default=list(planners.PRESETS), choices=planners.PRESETS)
    p.add_argument("--steps", type=int, help="steps for every preset instead of its own")
    p.add_argument("--every", type=int, default=50, help="steps between the reward probes (default 50)")
    p.add_argument("--out", type=Path, default=Path("docs"), help="output folder (default docs/)")
    p.add_argument("--from-json", type=Path, help="redraw planners.md from this planners.json")
    return p.parse_args(argv)


def check(args: argparse.Namespace) -> str | None:
    """The first wrong argument, in one line; None if all are fine."""
    if args.agents < 1 or args.seed < 0 or args.every < 1:
        return "--agents and --every must be >= 1, --seed >= 0"
    if args.steps is not None and args.steps < planners.FIGURE_STEPS // 10:
        return f"--steps must be >= {planners.FIGURE_STEPS // 10}"
    if args.from_json is not None and not args.from_json.is_file():
        return f"--from-json: no such file {args.from_json}"
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    error = check(args)
    if error:
        print(f"compare_planners.py: error: {error}", file=sys.stderr)
        return 2
    if args.from_json:
        report = json.loads(args.from_json.read_text())
        return write(args.out, report["meta"], report["results"])
    torch.set_num_threads(1)
    results = {}
    for preset in args.presets:
        results[preset] = planners.compare(preset, args.steps, args.agents, args.seed, args.every)
        by = results[preset]
        print(f"{preset}: " + ", ".join(f"{n} {by[n]['ms_per_step']:.1f} ms/step" for n in by), flush=True)
    cem = compose_config(["actuation=cem"]).actuation
    meta = {
        "command": " ".join(["python scripts/compare_planners.py", *(shlex.quote(a) for a in argv)]),
        "agents": args.agents,
        "seed": args.seed,
        "every": args.every,
        "cem": ", ".join(f"{k} {v}" for k, v in cem.items() if k != "_target_")
        + f": {cem.candidates * cem.iterations} anticipations a step",
        "device": "cpu, 1 thread",
        "machine": f"{platform.machine()} ({os.cpu_count()} cores), torch {torch.__version__}",
        **machine(),
    }
    return write(args.out, meta, results)


def write(out: Path, meta: dict, results: dict) -> int:
    out.mkdir(parents=True, exist_ok=True)
    save_json(out / "planners.json", {"meta": meta, "results": results})
    text = planners.markdown(results, meta)
    write_atomic(out / "planners.md", lambda f: f.write(text.encode()))
    print(f"wrote {out / 'planners.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
