"""Diagnostics of the actuation's choice: anticipated reward, predicted against true.

At a step ``t`` each candidate command ``m_i`` gets the reward its devices anticipate (eq 15,
:meth:`Actuation.anticipate`) and a *true* one-step reward: the environment and the motivation
are copied once per candidate, the copy executes ``m_i``, and the reward function scores the
``Motiv(t+1)`` that results against ``Motiv(t)`` (P from the error Πs would make on it). The
*argmax regret* is ``max_i true_i − true_(argmax_i predicted_i)``: what the choice loses
against the best candidate (0 for a perfect ranking, whatever the predicted values' scale).

A *probe* is a second set of devices trained on exactly the pairs the driving agent learns
(its stream), so any predictor can be scored on any run's data: the probe never acts. A probe
with the driver's own config is the driver, bit for bit.

The true reward needs an environment whose ``state_dict`` is per-agent tensors and whose step
draws no random numbers (``SinusoidalLight``); with the horizon T > 1 the predicted values
still span T steps while the true ones span one.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from omegaconf import DictConfig

from selfdev_torch.agent import Agent, build_devices
from selfdev_torch.envs.base import Environment
from selfdev_torch.predictors.base import DEVICES, Devices, Predictor, mean_abs_error, squeeze_state
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import Simulation, _predictor_factory, build
from selfdev_torch.types import DIM_M, ConfigError, State, Tensor


def regret(predicted: Tensor, true: Tensor) -> Tensor:
    """Argmax regret ``max true − true[argmax predicted]``; ``(..., N)`` twice → ``(...)``."""
    chosen = true.gather(-1, predicted.argmax(-1, keepdim=True))[..., 0]
    return true.max(-1).values - chosen


def true_rewards(agent: Agent, env: Environment, commands: Tensor) -> Tensor:
    """The one-step reward of every normalised candidate ``commands (A, N, 2)`` → ``(A, N)``.

    Nothing of ``agent`` or ``env`` changes: copies, one row per agent and candidate, step.
    """
    agents, n = commands.shape[:2]
    world = copy.deepcopy(env)
    state = env.state_dict()
    if any(not torch.is_tensor(v) or v.dim() == 0 or v.shape[0] != agents for v in state.values()):
        raise ConfigError("env", f"{type(env).__name__}: the true reward needs per-agent state tensors")
    world.load_state_dict({k: v.repeat_interleave(n, 0) for k, v in state.items()})
    motivation = copy.deepcopy(agent.motivation)
    motivation.load_state_dict(_repeat(agent.motivation.state_dict(), n))
    flat = commands.reshape(agents * n, DIM_M)
    sensory, _ = world.step(agent.normalisation.motor_units(flat))
    s_next = agent.normalisation.sensory(sensory)
    sm = torch.cat([flat, agent.s.repeat_interleave(n, 0)], dim=-1)
    s_hat, _ = agent.predictors.s.predict(sm.reshape(agents, n, -1), agent.states.s)
    error = mean_abs_error(s_hat.clamp(0.0, 1.0), s_next.reshape(agents, n, -1)).reshape(-1)
    motiv = motivation.update(sm, s_next, error)
    previous = agent.motiv.repeat_interleave(n, 0)
    return agent.motivation.reward(motiv, previous).reshape(agents, n)


def predicted_rewards(agent: Agent, devices: Devices, states: Devices, commands: Tensor) -> Tensor:
    """The reward ``devices`` anticipate for ``commands (A, N, 2)`` (eq 15) → ``(A, N)``.

    ``states`` are the devices' states after ``SM(t−1)``; Πm's is advanced over it first, as
    :meth:`Agent.act` does.
    """
    states = advanced_states(agent, devices, states)
    with torch.no_grad():
        return agent.actuation.anticipate(commands, agent.s, agent.motiv, devices, states)


def advanced_states(agent: Agent, devices: Devices, states: Devices) -> Devices:
    """``states`` with Πm's advanced over ``SM(t−1)``, as :meth:`Agent.act` does before it plans."""
    if agent.sm_previous is None:
        return states
    _, advanced = devices.m.predict(agent.sm_previous[:, None], states.m)
    return states._replace(m=squeeze_state(advanced))


class Tee(Predictor):
    """The driver's device, whose every ``learn`` pair is also learned by a probe device."""

    def __init__(self, driver: Predictor, probe: Predictor) -> None:
        self.driver, self.probe = driver, probe
        self.probe_state = probe.initial_state(driver.agents)
        self.agents, self.in_dim, self.out_dim = driver.agents, driver.in_dim, driver.out_dim

    def initial_state(self, agents: int) -> State:
        return self.driver.initial_state(agents)

    def warmup_step(self) -> int | None:
        return self.driver.warmup_step()  # the driver acts: its warm-up decides the moves

    def predict(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        return self.driver.predict(x, state)

    def learn(self, x: Tensor, target: Tensor, state: State) -> tuple[Tensor, State]:
        self.probe_state = self.probe.learn(x, target, self.probe_state)[1]
        return self.driver.learn(x, target, state)

    def state_dict(self) -> dict:
        return {"driver": self.driver.state_dict(), "probe": self.probe.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.driver.load_state_dict(state["driver"])
        self.probe.load_state_dict(state["probe"])


@dataclass
class Record:
    """What :func:`probe_run` measured; arrays over the checked steps ``steps (K,)``."""

    steps: np.ndarray
    commands: np.ndarray  # (N, 2) normalised candidates (the grid), or (K, A, N, 2)
    true: np.ndarray  # (K, A, N)
    driver: np.ndarray  # (K, A, N) the driving agent's anticipated rewards
    probe: np.ndarray | None = None  # (K, A, N) the probe's
    regret: dict[str, np.ndarray] = field(default_factory=dict)  # "driver"/"probe": (K, A)


def probe_run(cfg: DictConfig, steps: int, every: int, probe_cfg: DictConfig | None = None) -> Record:
    """Runs ``cfg`` for ``steps`` steps; every ``every`` steps records the landscapes and regrets.

    ``probe_cfg``: a config whose ``predictor``/``predictors`` give the probe devices (the
    driving agent's data trains them; they never act); None for no probe.
    """
    agent, env, _ = build(cfg)
    tees = None
    if probe_cfg is not None:
        rng = AgentRNG.for_population(cfg.seed, agent.agents, agent.device)
        try:
            made = build_devices(Devices(*(_predictor_factory(probe_cfg, name) for name in DEVICES)), rng)
        except ConfigError as error:  # the probe's devices share the config's predictor keys
            raise ConfigError(f"probe {error.key}", error.message) from None
        tees = Devices(*(Tee(d, p) for d, p in zip(agent.predictors, made, strict=True)))
        agent.predictors = tees
    simulation = Simulation(agent, env)
    stream = AgentRNG.for_population(cfg.seed, agent.agents, agent.device).child("diagnostics")
    rows: dict[str, list] = {"steps": [], "commands": [], "true": [], "driver": [], "probe": []}
    for t in range(steps):
        if t % every == 0:
            commands = agent.actuation.generator.generate(agent.agents, stream)
            rows["steps"].append(t)
            rows["commands"].append(commands)
            rows["true"].append(true_rewards(agent, env, commands))
            drivers = Devices(*(getattr(p, "driver", p) for p in agent.predictors))
            rows["driver"].append(predicted_rewards(agent, drivers, agent.states, commands))
            if tees is not None:
                probes = Devices(*(t.probe for t in tees))
                states = Devices(*(t.probe_state for t in tees))
                rows["probe"].append(predicted_rewards(agent, probes, states, commands))
        simulation.step()
    return _record(rows)


def _record(rows: dict[str, list]) -> Record:
    stack = {k: torch.stack(v).cpu().numpy() for k, v in rows.items() if k != "steps" and v}
    commands = stack["commands"]
    if np.all(commands == commands[:1]):  # a fixed grid: store it once
        commands = commands[0, 0]
    record = Record(np.asarray(rows["steps"]), commands, stack["true"], stack["driver"], stack.get("probe"))
    for name in ("driver", "probe"):
        if name in stack:
            predicted, true = torch.from_numpy(stack[name]), torch.from_numpy(stack["true"])
            record.regret[name] = regret(predicted, true).numpy()
    return record


def _repeat(state: dict, n: int) -> dict:
    """Each per-agent tensor of a state dict repeated ``n`` times along the agent dimension."""
    return {k: v.repeat_interleave(n, 0) if _per_agent(v) else v for k, v in state.items()}


def _per_agent(value) -> bool:
    return torch.is_tensor(value) and value.dim() > 0
