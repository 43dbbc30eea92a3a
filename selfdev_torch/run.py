"""The runner: builds an agent and an environment from a config and runs them.

See docs/architecture.md, "One time step" and "Outputs".
"""

from __future__ import annotations

import inspect
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from selfdev_torch import checks
from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.outputs import Recorder, save_json, save_trajectory, summarise
from selfdev_torch.predictors.base import Devices
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import MOTIVATION, MOTOR, SENSORY, TRAJECTORY_KEYS, ConfigError


def resolve_device(value: Any) -> torch.device:
    """``device``: ``cpu``, ``cuda`` or ``cuda:<index>`` of an available GPU."""
    allowed = "cpu, cuda, cuda:<index>"
    try:
        device = torch.device(value)
    except (RuntimeError, TypeError):
        raise ConfigError("device", f"must be one of {allowed}; got {value!r}") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError("device", f"{value!r} asked for, but CUDA is not available here; use cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError("device", f"{value!r}: only {torch.cuda.device_count()} GPU(s) here")
    elif device.type != "cpu":
        raise ConfigError("device", f"must be one of {allowed}; got {value!r}")
    return device


def instantiate(node: Any, key: str, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` whose errors become a :class:`ConfigError` under ``key``."""
    if not isinstance(node, DictConfig) or "_target_" not in node:
        raise ConfigError(key, f"must be a config node with a _target_, got {node!r}")
    try:
        return hydra.utils.instantiate(node, **kwargs)
    except InstantiationException as error:
        raise _config_error(error.__cause__, key, node) from None


def _config_error(cause: BaseException | None, key: str, node: DictConfig) -> ConfigError:
    if isinstance(cause, ConfigError):
        return cause.under(key)
    if isinstance(cause, TypeError) and "argument" in str(cause):
        target = hydra.utils.get_class(node._target_)
        allowed = [n for n in inspect.signature(target).parameters if n not in _FILLED]
        return ConfigError(key, f"{cause}; allowed keys: {', '.join(allowed)}")
    return ConfigError(key, f"cannot build {node.get('_target_')}: {cause}")


_FILLED = ("self", "agents", "in_dim", "out_dim", "rng", "device")  # filled in by the agent


def build(cfg: DictConfig) -> tuple[Agent, Environment, torch.device]:
    """The environment and agent of a config; every wrong value raises :class:`ConfigError`."""
    checks.integer("steps", cfg.get("steps"), 1)
    agents = checks.integer("agents", cfg.get("agents"), 1)
    seed = checks.integer("seed", cfg.get("seed"), 0)
    checks.integer("log.flush_every", OmegaConf.select(cfg, "log.flush_every"), 1)
    device = resolve_device(cfg.get("device"))
    threads = cfg.get("threads")
    if threads is not None:
        torch.set_num_threads(checks.integer("threads", threads, 1))
    env = instantiate(cfg.env, "env")
    reward = instantiate(cfg.motivation.get("reward"), "motivation.reward")
    motivation = instantiate(cfg.motivation, "motivation", reward=reward)
    actuation = instantiate(cfg.actuation, "actuation")
    factories = Devices(*(_predictor_factory(cfg, name) for name in Devices._fields))
    rng = AgentRNG.for_population(seed, agents, device)
    try:
        agent = Agent(factories, motivation, actuation, env.motor_ranges, env.sensory_ranges, rng)
    except ConfigError as error:  # key "<device>.<argument>": name it as the user set it
        device_name, _, argument = error.key.partition(".")
        if device_name not in Devices._fields:
            raise
        own = OmegaConf.select(cfg, f"predictors.{device_name}") is not None
        prefix = f"predictors.{device_name}" if own else "predictor"
        raise ConfigError(f"{prefix}.{argument}", error.message) from None
    return agent, env, device


def _predictor_factory(cfg: DictConfig, device: str) -> Any:
    """The device's own ``predictors.<device>`` if set alone, else the shared ``predictor``."""
    own = OmegaConf.select(cfg, f"predictors.{device}")
    if own is not None:
        return instantiate(own, f"predictors.{device}")
    return instantiate(cfg.predictor, "predictor")


def run(cfg: DictConfig, out_dir: Path) -> dict[str, Any]:
    """Runs ``cfg.steps`` steps; writes ``trajectory.npz``, ``metrics.json`` and ``tb/``.

    Returns the metrics. Raises :class:`ConfigError` before writing anything if the config is
    wrong, and :class:`NonFiniteError` (writing neither trajectory nor metrics) on NaN/inf.
    """
    agent, env, device = build(cfg)
    out_dir = Path(out_dir)
    from torch.utils.tensorboard import SummaryWriter  # slow import: only once the config is good

    writer = SummaryWriter(str(out_dir / "tb"))
    writer.add_text("config", _as_markdown(OmegaConf.to_yaml(cfg, resolve=True)), 0)
    steps = cfg.steps
    simulation = Simulation(agent, env, cfg.seed)
    recorder = Recorder(agent.agents, steps, device, cfg.log.flush_every, writer, simulation.keys)
    start = time.perf_counter()
    try:
        simulation.run(steps, recorder)
        recorder.flush()
        wall = time.perf_counter() - start
        trajectory = recorder.trajectory()
        metrics = {
            "steps": steps,
            "agents": agent.agents,
            "wall_s": wall,
            "agent_steps_per_s": agent.agents * steps / wall,
            "final": summarise(trajectory),
        }
        log_hparams(writer, cfg, metrics)
    finally:
        writer.close()
    save_trajectory(out_dir / "trajectory.npz", trajectory)
    save_json(out_dir / "metrics.json", metrics)
    return metrics


class Simulation:
    """The closed loop of one population: agent and environment stepping together (docs/architecture.md)."""

    def __init__(self, agent: Agent, env: Environment, seed: int) -> None:
        self.agent, self.env = agent, env
        self.rng = AgentRNG.for_population(seed, agent.agents, agent.device).child("environment")
        self.reset()

    @property
    def keys(self) -> tuple[str, ...]:
        """The trajectory's arrays (docs/architecture.md, "Outputs"), then ``disagreement_*``."""
        return TRAJECTORY_KEYS + tuple(self.agent.disagreement())

    def reset(self) -> None:
        a = self.agent
        self.sensory = self.env.reset(a.agents, self.rng, a.device)
        light = self.env.light()
        self.light = {"light_pan": light[:, 0], "light_tilt": light[:, 1]}
        self.motiv = a.reset(self.sensory)
        self.error_s = self.error_motiv = torch.ones(a.agents, device=a.device)  # nothing predicted yet

    def step(self) -> dict[str, torch.Tensor]:
        """One time step; returns its row of the trajectory (each value ``(A,)``)."""
        command, expected, error_m = self.agent.act()
        row = dict(zip(MOTOR, command.unbind(-1), strict=True))
        row.update(zip(SENSORY, self.sensory.unbind(-1), strict=True))
        row.update(self.light)
        row.update(zip(MOTIVATION, self.motiv.unbind(-1), strict=True))
        row.update(reward=expected, error_m=error_m, error_s=self.error_s, error_motiv=self.error_motiv)
        row.update(self.agent.disagreement())
        self.sensory, self.light = self.env.step(command)
        self.motiv, self.error_s, self.error_motiv = self.agent.observe(self.sensory)
        return row

    def run(self, steps: int, recorder: Recorder, progress: bool = True) -> None:
        """``steps`` steps into ``recorder``, with a progress bar on a terminal."""
        bar = tqdm(total=steps, unit="step", disable=None if progress else True, mininterval=0.5)
        start, shown = time.perf_counter(), 0.0
        for t in range(steps):
            recorder.record(self.step())
            bar.update(1)
            now = time.perf_counter()
            if not bar.disable and now - shown > 0.5:
                bar.set_postfix_str(f"{self.agent.agents * (t + 1) / (now - start):,.0f} agent-steps/s")
                shown = now
        bar.close()


def log_hparams(writer: Any, cfg: DictConfig, metrics: dict[str, Any]) -> None:
    """The run's row in TensorBoard's HPARAMS tab, written into its own event folder.

    Hyperparameters: the resolved config, flattened (:func:`flat_config`). Metrics:
    ``final/<array>`` (metrics.json's ``final``) and ``agent_steps_per_s``, as scalars at step
    ``steps``. (``SummaryWriter.add_hparams`` would write them into a sub-folder, a second run.)
    """
    from torch.utils.tensorboard.summary import hparams

    values = {f"final/{key}": value for key, value in metrics["final"].items()}
    values["agent_steps_per_s"] = metrics["agent_steps_per_s"]
    events = writer._get_file_writer()
    for summary in hparams(flat_config(cfg), values):  # experiment, session start, session end
        events.add_summary(summary)
    for tag, value in values.items():
        writer.add_scalar(tag, value, metrics["steps"])


def flat_config(cfg: DictConfig) -> dict[str, bool | int | float | str]:
    """The resolved config as ``{"predictor.k": 3, ...}``; lists become strings, nulls are left out."""
    flat: dict[str, bool | int | float | str] = {}

    def visit(node: Any, key: str) -> None:
        if isinstance(node, dict):
            for name, value in node.items():
                visit(value, f"{key}.{name}" if key else str(name))
        elif isinstance(node, list):
            flat[key] = str(node)
        elif isinstance(node, bool | int | float | str):
            flat[key] = node

    visit(OmegaConf.to_container(cfg, resolve=True), "")
    return flat


def _as_markdown(text: str) -> str:
    """YAML as a TensorBoard text block (Markdown: indented lines keep their layout)."""
    return "\n".join("    " + line for line in text.splitlines())
