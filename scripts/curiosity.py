"""The curiosity bench on the noisy TV: docs/curiosity.json, its table in docs/curiosity.md, the figure.

    .venv/bin/python scripts/curiosity.py                          # 16 agents x 2000 steps, docs/
    .venv/bin/python scripts/curiosity.py --agents 4 --steps 300 --out /tmp/bench
    .venv/bin/python scripts/curiosity.py --from-json docs/curiosity.json   # redraw only

Each motivation runs as one population (seeds --seed...) on env=noisy_tv
(:mod:`selfdev_torch.curiosity_bench`). Writes <out>/curiosity.json (numbers, verdicts, how they
were made: the slow test reruns it and asserts the verdicts), <out>/figures/curiosity.png, and the
generated part of <out>/curiosity.md (between its bench markers; the file is made if absent).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from selfdev_torch import curiosity_bench as bench
from selfdev_torch.outputs import save_json


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=16, help="agents per population (default 16)")
    parser.add_argument("--steps", type=int, default=2000, help="steps per run (default 2000)")
    parser.add_argument("--seed", type=int, default=2000, help="seed of agent 0 (default 2000)")
    parser.add_argument("--out", type=Path, default=Path("docs"), help="output folder (default docs/)")
    parser.add_argument("--from-json", type=Path, help="redraw the table and figure from this curiosity.json")
    parser.add_argument(
        "--sweep", action="store_true", help="also sweep learning progress's split threshold and windows"
    )
    args = parser.parse_args(argv)
    if args.agents < 2 or args.steps < 10:
        parser.error("--agents must be >= 2 (an interval needs two) and --steps >= 10")
    if args.from_json:
        report = json.loads(args.from_json.read_text())
    else:
        report = bench.run_bench(args.steps, args.agents, args.seed)
        command = (
            f"python scripts/curiosity.py --agents {args.agents} --steps {args.steps} --seed {args.seed}"
        )
        if args.sweep:
            report["lp_sweep"] = bench.lp_sweep(args.steps, args.agents, args.seed)
            command += " --sweep"
        report["meta"] = {"agents": args.agents, "steps": args.steps, "seed": args.seed, "command": command}
        args.out.mkdir(parents=True, exist_ok=True)
        save_json(args.out / "curiosity.json", report)
    bench.write_bytes(args.out / "figures" / "curiosity.png", bench.figure(report["results"]))
    bench.write_report(args.out / "curiosity.md", report)
    for label, verdict in report["verdicts"].items():
        print(f"{label}: {verdict}")
    print(f"wrote {args.out / 'curiosity.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
