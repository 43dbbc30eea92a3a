"""Speed of the agent-environment loop, in agent-steps per second.

    python scripts/benchmark.py                       # Elman x3, N=25, T=5, agents 1 and 256
    python scripts/benchmark.py --agents 1 64 1024 --steps 200 --device cuda
    python scripts/benchmark.py --override predictor=prototype

Each configuration is built from the real Hydra config, warmed up for a few steps, then timed
over ``--steps`` steps (no TensorBoard, no files). The last line of each configuration gives
agent-steps/s; ``--json PATH`` also writes the figures to a file.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from selfdev_torch.config import compose_config
from selfdev_torch.outputs import Recorder
from selfdev_torch.run import Simulation, build

PAPER_LOOP = ["predictor=elman", "actuation.candidates=25", "actuation.horizon=5"]


def measure(overrides: list[str], agents: int, steps: int, warmup: int, device: str) -> float:
    """Agent-steps/s of ``steps`` steps after ``warmup`` untimed ones."""
    cfg = compose_config([*overrides, f"agents={agents}", f"steps={warmup + steps}", f"device={device}"])
    agent, env, dev = build(cfg)
    recorder = Recorder(agents, warmup + steps, dev, cfg.log.flush_every)
    sim = Simulation(agent, env)
    sim.run(warmup, recorder, progress=False)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    sim.run(steps, recorder, progress=False)
    recorder.flush()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    return agents * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agents", type=int, nargs="+", default=[1, 256], help="population sizes to time")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per configuration")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps before timing")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (config default: 1)")
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    overrides = PAPER_LOOP + args.override + ([f"threads={args.threads}"] if args.threads else [])
    print(f"loop: {' '.join(overrides)} | device {args.device} | torch {torch.__version__}")
    results = {}
    for agents in args.agents:
        rate = measure(overrides, agents, args.steps, args.warmup, args.device)
        results[agents] = rate
        print(
            f"agents={agents:5d}: {rate:12,.0f} agent-steps/s  ({rate / agents:8,.1f} steps/s, "
            f"{torch.get_num_threads()} threads)"
        )
    if args.json:
        args.json.write_text(
            json.dumps(
                {"overrides": overrides, "device": args.device, "agent_steps_per_s": results}, indent=2
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
