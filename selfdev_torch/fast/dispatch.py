"""The choice of the step for a built run: the fast step where it is supported, else eager."""

from __future__ import annotations

import sys
from typing import Any

from omegaconf import DictConfig

from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.fast.support import compile_mode, kind, unsupported


def simulation_for(cfg: DictConfig, agent: Agent, env: Environment) -> Any:
    """The loop of a built run: the fast step (:mod:`selfdev_torch.fast`) unless ``compile=false``
    or the run has a part it does not implement. Its ``step_kind`` says which, and why: with
    ``compile=true`` that line also goes to stderr (one line; errors stay one line too: a
    warning printed before one would make two, so ``auto`` keeps it to metrics.json)."""
    mode = compile_mode(cfg)
    reason = "compile=false" if mode == "false" else unsupported(cfg, agent, env)
    if reason is None and kind(agent) == "neural":
        from selfdev_torch.fast.neural import FastNeuralSimulation

        return FastNeuralSimulation(agent, env, compiled=compiles(mode, cfg.steps, agent))
    if reason is None and kind(agent) == "rls":
        from selfdev_torch.fast.rls import FastRLSSimulation

        return FastRLSSimulation(agent, env)
    if reason is None:
        from selfdev_torch.fast.prototype import FastSimulation

        return FastSimulation(agent, env)
    from selfdev_torch.run import Simulation  # run.py imports this module

    simulation = Simulation(agent, env)
    simulation.step_kind = f"eager: {reason}"
    if mode == "true":
        print(f"compile: {reason}; runs eagerly", file=sys.stderr)
    return simulation


# compile=auto compiles the neural step of one agent from this many steps on, and of a population
# in lanes (Elman or MLP devices) of POPULATION_FROM agents or more (REPLAY_FROM where every
# device makes replay updates, as the default training does: its compiled step saves more a
# step) from POPULATION_STEPS steps on (conf/config.yaml says why)
COMPILE_FROM_STEPS = 20_000
POPULATION_FROM, REPLAY_FROM, POPULATION_STEPS = 256, 64, 10_000


def compiles(mode: str, steps: int, agent: Agent) -> bool:
    """Whether the neural fast step runs compiled: ``compile=true``, or ``auto`` on a run long
    enough to repay compiling with an empty cache: one agent (:data:`COMPILE_FROM_STEPS`), or a
    population of :data:`POPULATION_FROM` agents or more whose graphs run in lanes, or
    :data:`REPLAY_FROM` with replay updates in every device (:data:`POPULATION_STEPS`). Between
    them, and for GRU or LSTM populations, the compiled step was not measured faster."""
    if mode != "auto":
        return mode == "true"
    if agent.agents == 1:
        return steps >= COMPILE_FROM_STEPS
    from selfdev_torch.fast import lanes
    from selfdev_torch.fast.neural import replays

    smallest = REPLAY_FROM if all(replays(p) for p in agent.predictors) else POPULATION_FROM
    return agent.agents >= smallest and steps >= POPULATION_STEPS and lanes.applies(agent)


def agent_steps_per_s(agents: int, steps: int, seconds: float, first_step_s: float | None) -> float:
    """The rate of ``steps`` steps over ``seconds``, the first step (``compile_s``) left out when
    others followed it."""
    if first_step_s is None or steps < 2:
        return agents * steps / max(seconds, 1e-9)
    return agents * (steps - 1) / max(seconds - first_step_s, 1e-9)
