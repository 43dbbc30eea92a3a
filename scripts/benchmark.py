"""Speed of the agent-environment loop, beside a plain eager baseline timed in the same run.

    python scripts/benchmark.py                          # Elman x3 (N=25, T=5; 2 trainings), default loop
    python scripts/benchmark.py --agents 1 256 --threads 1 2
    python scripts/benchmark.py --loops default --compile false true
    python scripts/benchmark.py --profile                # where the project's step spends its time

The baseline is the loop a user writes first, not the project's step
(selfdev_torch/fast/bench.py): one agent, ``nn.RNNCell`` plus ``nn.Linear`` for each of Πm, Πs,
Πmotiv, Adam through autograd, N=25, T=5, one agent after another. Each project configuration is
run as ``selfdev-run`` runs it, ``--steps`` steps from its start with TensorBoard and the run
folder (a temporary one), and its figures are that run's own metrics.json: agent-steps/s
(its first step left out) and ``compile_s`` (the time to that first step); printed with the
ratio to the baseline and the memory per agent (the agent's state). A prototype memory fills
one slot a step, so a longer run is slower per step: compare runs of the same ``--steps``.
The machine is shared: read the ratios, and the load printed at the top.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch

from selfdev_torch.fast.bench import measure, time_baseline
from selfdev_torch.outputs import save_json
from selfdev_torch.predictors.neural import PLAIN

ELMAN = ["predictor=elman", "actuation.candidates=25", "actuation.horizon=5"]
LOOPS = {
    "elman": ELMAN,  # the default training: Adam, standardisation, 8 replay updates per pair, warm-up
    # the paper's plain training with the default Adam: one update per pair, as the baseline trains
    "elman_plain": [*ELMAN, *(f"predictor.{key}={str(value).lower()}" for key, value in PLAIN.items())],
    "default": [],  # prototype x3, 7x7 grid, T=1
    "rls": ["predictor=rls"],  # RLS x3 on the default loop (fast/rls.py); no goal set
}
# the speed goals, on a 2-core CPU: (loop, agents, threads) -> (agent-steps/s, times the baseline)
GOALS = {
    ("elman", 1, 1): (2_000, 10),
    ("elman", 1024, 2): (100_000, 400),
    ("elman_plain", 1, 1): (2_000, 10),  # the goals for the Elman loop, for both trainings
    ("elman_plain", 1024, 2): (100_000, 400),
    ("default", 1, 1): (1_500, 0),
    ("default", 256, 2): (30_000, 0),
}


def verdict(loop: str, agents: int, threads: int, rate: float, baseline: float) -> str:
    """`` | goal ≥ R agent-steps/s (≥ Kx): met`` (or ``missed``) where a goal is set, else ``""``."""
    if (loop, agents, threads) not in GOALS:
        return ""
    goal, times = GOALS[loop, agents, threads]
    met = rate >= goal and rate >= times * baseline
    ratio = f" and >= {times}x" if times else ""
    return f" | goal >= {goal:,} agent-steps/s{ratio}: {'met' if met else 'missed'}"


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--loops", nargs="+", default=list(LOOPS), choices=list(LOOPS), help="loops to time")
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 256], help="population sizes to time")
    parser.add_argument("--threads", type=int, nargs="+", default=[1], help="torch CPU threads to time")
    parser.add_argument("--compile", nargs="+", default=["auto"], help="values of the compile key to time")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per configuration")
    parser.add_argument("--warmup", type=int, default=20, help="untimed baseline steps before timing it")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides")
    parser.add_argument("--profile", action="store_true", help="cProfile the timed steps (slows them)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    loads = os.getloadavg()
    load = loads[0]
    uptime = ", ".join(f"{value:.2f}" for value in loads)
    print(f"torch {torch.__version__} | device {args.device} | {os.cpu_count()} CPUs | load average {uptime}")
    torch.set_num_threads(1)
    baseline = time_baseline(args.steps, args.warmup)
    print(f"baseline (nn.RNNCell + Linear, autograd, one agent at a time): {baseline:,.0f} agent-steps/s")
    results = []
    for loop in args.loops:
        for compile_value in args.compile:
            for threads in args.threads:
                for agents in args.agents:
                    overrides = [*LOOPS[loop], *args.override, f"device={args.device}"]
                    overrides += [f"threads={threads}", f"compile={compile_value}"]
                    row = measure(overrides, agents, args.steps, args.profile)
                    row.update(loop=loop, agents=agents, threads=threads, compile=compile_value)
                    results.append(row)
                    rate = row["agent_steps_per_s"]
                    print(
                        f"{loop:8s} compile={compile_value:5s} fast={row['fast']!s:5s} threads={threads} "
                        f"agents={agents:5d}: {rate:10,.0f} agent-steps/s ({rate / agents:8,.1f} steps/s) "
                        f"{rate / baseline:7.1f}x baseline | {row['bytes_per_agent'] / 1024:7.1f} KiB/agent "
                        f"| compile_s {row['compile_s']:.2f}{verdict(loop, agents, threads, rate, baseline)}"
                    )
    if args.json:
        report = {"baseline_steps_per_s": baseline, "load": load, "torch": torch.__version__}
        report["results"] = results
        save_json(args.json, report)


if __name__ == "__main__":
    main()
