"""The benchmark's parts (scripts/benchmark.py): the plain eager baseline and the timing of a
configuration of the project.

The baseline is the loop a user writes first, written here and not taken from the project: one
agent, ``nn.RNNCell`` plus ``nn.Linear`` for each of Πm, Πs, Πmotiv, Adam through autograd, the
paper's N=25 grid and T=5 rollout, P, F and σ computed directly (eqs 4-6, windows of 100 and 2,
the default weights); a population is run one agent after another, so its agent-steps/s is its
steps/s.
"""

from __future__ import annotations

import cProfile
import math
import pstats
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from selfdev_torch.config import compose_config
from selfdev_torch.run import Runner, build


class PlainLoop:
    """The baseline: one agent of the Elman loop written straightforwardly (see the module doc)."""

    def __init__(self, seed: int = 0, side: int = 5, horizon: int = 5, hidden: int = 12) -> None:
        torch.manual_seed(seed)
        self.nets = [(nn.RNNCell(6, hidden), nn.Linear(hidden, out)) for out in (2, 4, 6)]  # m, s, motiv
        params = [p for cell, readout in self.nets for p in (*cell.parameters(), *readout.parameters())]
        self.optimizer = torch.optim.Adam(params, lr=0.01)
        self.hidden = [torch.zeros(1, hidden) for _ in self.nets]
        axis = torch.linspace(0.0, 1.0, side)
        self.grid = torch.cartesian_prod(axis, axis)  # (N, 2) normalised commands
        self.horizon = horizon
        self.alpha = torch.tensor([1.0, 1.0, 1.0, 1.0, 0.0, 0.0])
        self.phase, self.head = 0.0, torch.zeros(2)
        self.keys: list[int] = []
        self.s = self._sense()
        self.previous_s = self.s
        self.motiv = torch.tensor([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
        self.sm_previous: torch.Tensor | None = None

    def _sense(self) -> torch.Tensor:
        light = torch.tensor([40.0 * math.sin(self.phase), 20.0 * math.sin(self.phase + math.pi / 2)])
        s = torch.cat([light - self.head, self.head])
        low = torch.tensor([-130.0, -65.0, -90.0, -45.0])
        return (s - low) / torch.tensor([260.0, 130.0, 180.0, 90.0])

    def step(self) -> None:
        with torch.no_grad():  # anticipate every candidate over the horizon
            x = torch.cat([self.grid, self.s.expand(len(self.grid), 4)], dim=1)
            h = [state.expand(len(self.grid), -1) for state in self.hidden]
            total, previous = torch.zeros(len(self.grid)), self.motiv.expand(len(self.grid), 6)
            for _ in range(self.horizon):
                h = [cell(x, state) for (cell, _), state in zip(self.nets, h, strict=True)]
                readouts = [readout for _, readout in self.nets]
                m, s, motiv = (out(state).clamp(0, 1) for out, state in zip(readouts, h, strict=True))
                rewarded = torch.cat([(motiv[:, :2] - previous[:, :2]).clamp(min=0), motiv[:, 2:]], 1)
                total += (rewarded * self.alpha).sum(1)
                previous, x = motiv, torch.cat([m, s], dim=1)
        command = self.grid[total.argmax()]
        limit = torch.tensor([90.0, 45.0])
        self.head = torch.minimum(torch.maximum(self.head + command * 6.0 - 3.0, -limit), limit)
        self.phase += 0.05
        sm = torch.cat([command, self.s])
        s_next = self._sense()
        key = tuple((torch.cat([sm, s_next]) * 4).long().clamp(0, 3).tolist())
        self.keys = [*self.keys[-99:], hash(key)]
        error_s = self._learn(1, sm, s_next)
        familiarity = self.keys.count(self.keys[-1]) / 100
        sigma = 1 - (s_next - self.s).abs().clamp(0, 1)  # a window of 2: the mean is S(t)
        self.motiv = torch.cat([torch.tensor([1 - min(error_s, 1.0), familiarity]), sigma])
        self._learn(2, sm, self.motiv)
        if self.sm_previous is not None:
            self._learn(0, self.sm_previous, command)
        self.sm_previous, self.s = sm, s_next

    def _learn(self, device: int, x: torch.Tensor, target: torch.Tensor) -> float:
        """One Adam step of one device on one pair, through autograd; returns its error before it."""
        cell, readout = self.nets[device]
        h = cell(x[None], self.hidden[device])
        y = readout(h)
        loss = 0.5 * ((y - target) ** 2).mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        self.hidden[device] = h.detach()
        return (y.detach() - target).abs().mean().item()


def time_baseline(steps: int, warmup: int) -> float:
    """Steps/s of one baseline agent (= agent-steps/s of a population run one after another)."""
    loop = PlainLoop()
    for _ in range(warmup):
        loop.step()
    start = time.perf_counter()
    for _ in range(steps):
        loop.step()
    return steps / (time.perf_counter() - start)


def measure(overrides: list[str], agents: int, steps: int, profile: bool = False) -> dict:
    """A ``steps``-step run as ``selfdev-run`` makes it (:class:`Runner`: rows, TensorBoard,
    trajectory.npz and metrics.json, into a temporary folder): its ``agent_steps_per_s`` and
    ``compile_s`` from metrics.json, so the benchmark's figures are the app's, over the same
    steps; and the memory per agent (the agent's state)."""
    cfg = compose_config([*overrides, f"agents={agents}", f"steps={steps}", "checkpoint.every=0"])
    agent, env, _ = build(cfg)
    profiler = cProfile.Profile() if profile else None
    with tempfile.TemporaryDirectory(prefix="selfdev-bench-") as folder:
        runner = Runner(cfg, agent, env, Path(folder), resume=False)
        if profiler:
            profiler.enable()
        metrics = runner.run()
        if profiler:
            profiler.disable()
            pstats.Stats(profiler).sort_stats("tottime").print_stats(15)
    return {
        "agent_steps_per_s": metrics["agent_steps_per_s"],
        "bytes_per_agent": _tensor_bytes(runner.simulation.state_dict()) / agents,
        "compile_s": metrics["compile_s"],
        "fast": metrics["step"] in ("fast", "compiled"),
    }


def _tensor_bytes(value: object) -> int:
    if isinstance(value, torch.Tensor):
        return value.numel() * value.element_size()
    if isinstance(value, dict):
        return sum(_tensor_bytes(v) for v in value.values())
    if isinstance(value, list | tuple):
        return sum(_tensor_bytes(v) for v in value)
    return 0
