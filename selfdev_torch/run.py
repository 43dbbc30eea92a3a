"""The runner: builds an agent and an environment from a config and runs them.

See docs/architecture.md, "One time step" and "Outputs".
"""

from __future__ import annotations

import functools
import inspect
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.errors import InstantiationException
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from selfdev_torch import checkpoint, checks, fast, sizes
from selfdev_torch.agent import Agent
from selfdev_torch.envs.base import Environment
from selfdev_torch.fast.dispatch import agent_steps_per_s, simulation_for
from selfdev_torch.fast.threads import ThreadTuner
from selfdev_torch.outputs import Recorder, RowStore, as_markdown, log_hparams, save_json
from selfdev_torch.predictors.base import Devices
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import (
    MOTOR,
    SENSORY,
    TRAJECTORY_KEYS,
    ConfigError,
    NonFiniteError,
    Tensor,
)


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


def check_sizes(cfg: DictConfig) -> torch.device:
    """The checks made before anything is allocated: sizes, seed, device and the memory a
    run of this size needs (:mod:`selfdev_torch.sizes`); returns the device."""
    checks.integer("steps", cfg.get("steps"), 1)
    agents = checks.integer("agents", cfg.get("agents"), 1)
    seed = checks.integer("seed", cfg.get("seed"), 0)
    if seed + agents - 1 > MAX_SEED:  # agent i's seed, seed + i, is an int64
        raise ConfigError("seed", f"must be an integer in [0, {MAX_SEED - agents + 1}] with agents={agents}")
    checks.integer("log.flush_every", OmegaConf.select(cfg, "log.flush_every"), 1)  # capped at steps
    checkpoint_every(cfg)
    fast.compile_mode(cfg)
    device = resolve_device(cfg.get("device"))
    sizes.check(cfg, device)
    return device


MAX_SEED = 2**63 - 1


def check_config(cfg: DictConfig) -> None:
    """Every check of :func:`build`, building a population of one agent only (no allocation
    that grows with ``agents``): the preflight of the command line."""
    check_sizes(cfg)
    one = cfg.copy()
    one.agents = 1
    build(one)


def build(cfg: DictConfig) -> tuple[Agent, Environment, torch.device]:
    """The environment and agent of a config; every wrong value raises :class:`ConfigError`."""
    device = check_sizes(cfg)
    threads = cfg.get("threads")
    if threads is not None:
        torch.set_num_threads(checks.integer("threads", threads, 1))
    env = instantiate(cfg.env, "env")
    reward = instantiate(cfg.motivation.get("reward"), "motivation.reward")
    motivation = instantiate(cfg.motivation, "motivation", reward=reward)
    actuation = instantiate(cfg.actuation, "actuation", reward=reward)
    factories = Devices(*(_predictor_factory(cfg, name) for name in Devices._fields))
    rng = AgentRNG.for_population(cfg.seed, cfg.agents, device)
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


def _check_partial(factory: Any, key: str) -> None:
    """A predictor partial's arguments exist, and so do those of the partials it holds; an
    optimizer partial is tried on one parameter, so ``lr: -1`` is named here, not mid-build."""
    if not isinstance(factory, functools.partial):
        return
    allowed, open_ended = _arguments(factory.func)
    for name, value in factory.keywords.items():
        if name not in allowed and not open_ended:
            shown = ", ".join(n for n in allowed if n not in _FILLED)
            raise ConfigError(f"{key}.{name}", f"no such argument; allowed: {shown}")
        _check_partial(value, f"{key}.{name}")
    if isinstance(factory.func, type) and issubclass(factory.func, torch.optim.Optimizer):
        try:
            factory([torch.zeros(1, requires_grad=True)])
        except (TypeError, ValueError, IndexError) as error:
            raise ConfigError(key, f"{factory.func.__name__} rejects its arguments: {error}") from None


def _arguments(func: Any) -> tuple[list[str], bool]:
    """The argument names ``func`` takes and whether it takes any (``**kwargs`` to no one);
    a class's ``**kwargs`` passed on to its base add the base's names (MLP's)."""
    names: list[str] = []
    classes = func.__mro__ if isinstance(func, type) else ()
    for init in [vars(c)["__init__"] for c in classes if "__init__" in vars(c)] or [func]:
        parameters = inspect.signature(init).parameters.values()
        names += [p.name for p in parameters if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
        if all(p.kind != p.VAR_KEYWORD for p in parameters):
            return names, False
    return names, True


def _predictor_factory(cfg: DictConfig, device: str) -> Any:
    """The device's own ``predictors.<device>`` if set alone, else the shared ``predictor``."""
    own = OmegaConf.select(cfg, f"predictors.{device}")
    key, node = (f"predictors.{device}", own) if own is not None else ("predictor", cfg.predictor)
    factory = instantiate(node, key)
    _check_partial(factory, key)
    return factory


def run(cfg: DictConfig, out_dir: Path, resume: bool = False) -> dict[str, Any]:
    """Runs ``cfg.steps`` steps into ``out_dir``: ``rows/``, ``trajectory.npz``, ``metrics.json``,
    ``checkpoint.pt`` and ``tb/``; with ``resume``, continues from the folder's checkpoint.

    Returns the metrics. Raises :class:`ConfigError` before writing anything if the config is
    wrong. On NaN/inf (:class:`NonFiniteError`), a signal (:class:`Interrupted`) or a failed
    write (:class:`OutputError`) it first saves the steps done (status ``failed`` or
    ``interrupted`` in metrics.json).
    """
    agent, env, _ = build(cfg)
    return Runner(cfg, agent, env, Path(out_dir), resume).run()


class Interrupted(Exception):
    """The run stopped on SIGINT or SIGTERM after saving its outputs and a checkpoint."""

    def __init__(self, signum: int, steps_done: int) -> None:
        super().__init__(f"{signal.Signals(signum).name} at step {steps_done}")
        self.signum, self.steps_done = signum, steps_done


class OutputError(Exception):
    """The run folder could not be written; the message says where the steps done went."""


class Runner:
    """One run into its folder: the loop, its checkpoints, and the outputs however it ends."""

    def __init__(self, cfg: DictConfig, agent: Agent, env: Environment, folder: Path, resume: bool):
        from torch.utils.tensorboard import SummaryWriter  # slow import: only once the config is good

        self.cfg, self.folder = cfg, folder
        self.simulation = simulation_for(cfg, agent, env)
        self.store = RowStore(folder, self.simulation.keys)
        self.start, self.wall_before = 0, 0.0
        if resume:
            state = checkpoint.load(folder, agent.device)
            self.simulation.load_state_dict(state["simulation"])
            self.start, self.wall_before = state["steps_done"], state["wall_s"]
        self.store.truncate(self.start)  # rows after the checkpoint are computed again
        if resume:
            self._check_rows()
        folder.mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(str(folder / "tb"), purge_step=self.start if resume else None)
        if not resume:
            self.writer.add_text("config", as_markdown(OmegaConf.to_yaml(cfg, resolve=True)), 0)
        flush_every = OmegaConf.select(cfg, "log.flush_every")
        self.recorder = Recorder(
            agent.agents, cfg.steps, agent.device, flush_every, self.writer, self.simulation.keys,
            store=self.store, start=self.start,
        )  # fmt: skip
        self.every = checkpoint_every(cfg)

    def _check_rows(self) -> None:
        """The rows on disk are those of the steps before the checkpoint, all of them."""
        try:
            covered = self.store.covered()
        except OSError as error:
            raise ConfigError("resume", f"{error}; the run cannot be resumed") from None
        if covered != self.start:
            message = f"{self.store.folder} holds {covered} steps, the checkpoint {self.start}"
            raise ConfigError("resume", f"{message}; the run cannot be resumed")

    def run(self) -> dict[str, Any]:
        stop = StopSignals()
        self.first_step_s: float | None = None
        error: Exception | None = None
        self.started = started = time.perf_counter()
        try:
            with stop:
                try:
                    self.simulation.run(
                        self.cfg.steps, self.recorder, start=self.start, after=self._after(stop)
                    )
                    self.recorder.flush()
                except (NonFiniteError, OSError) as failure:
                    error = failure
                self.wall = self.wall_before + time.perf_counter() - started
                self.session = time.perf_counter() - started
                if error is None:  # after a NaN the state is not worth resuming from: keep the last
                    self._checkpoint()
                status = "failed" if error else "interrupted" if stop.signum else "complete"
                metrics = self._finish(status, error)
        finally:
            self.writer.close()
        if isinstance(error, OSError):
            raise OutputError(f"cannot write {self.folder}: {error}") from None
        if error is not None:
            raise error
        if stop.signum:
            raise Interrupted(stop.signum, self.recorder.done)
        return metrics

    def _after(self, stop: StopSignals) -> Any:
        """Called after each step with the steps done: checkpoints; True stops the loop."""

        def after(done: int) -> bool:
            if self.first_step_s is None:  # compile_s: any compilation happens in the first step
                self.first_step_s = time.perf_counter() - self.started
            if self.every and done % self.every == 0 and done < self.cfg.steps:
                self.recorder.flush()
                self._checkpoint()
            return stop.signum is not None

        return after

    def _checkpoint(self) -> None:
        state = {
            "simulation": self.simulation.state_dict(),
            "steps_done": self.recorder.done,
            "wall_s": self.wall_before + time.perf_counter() - self.started,
        }
        checkpoint.save(self.folder, state)
        self.writer.flush()  # TensorBoard holds what the checkpoint holds

    def _finish(self, status: str, error: Exception | None) -> dict[str, Any]:
        """Writes trajectory.npz and metrics.json of the steps done; rescues them if it cannot.

        The steps done include the rows of a flush whose write failed (held in the recorder).
        """
        unsaved, agents = self.recorder.unsaved, self.simulation.agent.agents
        done = self.recorder.done + (0 if unsaved is None else len(unsaved))
        rate = agent_steps_per_s(agents, done - self.start, self.session, self.first_step_s)
        metrics: dict[str, Any] = {
            "status": status,
            "steps": self.cfg.steps,
            "steps_done": done,
            "agents": agents,
            "wall_s": self.wall,
            "agent_steps_per_s": rate,
            "compile_s": self.first_step_s or 0.0,
            "step": self.simulation.step_kind,
        }
        if error is not None:
            metrics["error"] = str(error)
        try:
            metrics["final"] = self.store.summary(done, extra=unsaved)
            if status == "complete":
                log_hparams(self.writer, self.cfg, metrics)
            self.store.write_trajectory(self.folder / "trajectory.npz", done, extra=unsaved)
            save_json(self.folder / "metrics.json", metrics)
        except OSError as failure:
            raise OutputError(self._rescue(failure, metrics)) from None
        return metrics

    def _rescue(self, failure: OSError, metrics: dict[str, Any]) -> str:
        """Saves the steps done outside the unwritable folder; returns the line saying where."""
        steps, cannot = metrics["steps_done"], f"cannot write {self.folder} ({failure})"
        try:
            rescue = Path(tempfile.mkdtemp(prefix="selfdev-rescue-"))
            self.store.write_trajectory(rescue / "trajectory.npz", steps, extra=self.recorder.unsaved)
            save_json(rescue / "metrics.json", {**metrics, "status": "failed"})
        except OSError as error:
            return f"{cannot}; nor could the {steps} steps done be saved elsewhere ({error})"
        return f"{cannot}; the {steps} steps done are saved in {rescue}"


def checkpoint_every(cfg: DictConfig) -> int:
    """``checkpoint.every``: steps between checkpoints, 0 for none but the last."""
    return checks.integer("checkpoint.every", OmegaConf.select(cfg, "checkpoint.every", default=0), 0)


class StopSignals:
    """While the loop runs, SIGINT and SIGTERM only set ``signum``: the loop ends its step and
    stops, and the run saves everything, rather than dying mid-write with a traceback."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self) -> StopSignals:
        self.signum: int | None = None
        self._old = {}
        if threading.current_thread() is threading.main_thread():  # handlers live there only
            self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)


class Simulation:
    """The closed loop of one population: agent and environment stepping together (docs/architecture.md)."""

    step_kind = "eager"  # "fast", or "eager: <why>" (simulation_for; metrics.json's "step")
    most_threads: int | None = None  # a step's own ceiling on the run's `threads` (fast/threads.py)

    def __init__(self, agent: Agent, env: Environment) -> None:
        self.agent, self.env = agent, env
        self.rng = agent.root_rng.child("environment")  # the agent's root stream, built once
        self.reset()

    @property
    def keys(self) -> tuple[str, ...]:
        """The trajectory's arrays (docs/architecture.md, "Outputs"), then the motivation's extra
        variables, the environment's extra ground truth and ``disagreement_*``."""
        extra = self.agent.motivation.extra + tuple(self.env.extra_truth)
        return TRAJECTORY_KEYS + extra + tuple(self.agent.disagreement())

    def reset(self) -> None:
        a = self.agent
        self.sensory = self.env.reset(a.agents, self.rng, a.device)
        self.light = self.env.truth()
        self.motiv = a.reset(self.sensory)
        self.error_s = self.error_motiv = torch.ones(a.agents, device=a.device)  # nothing predicted yet

    def state_dict(self) -> dict[str, Any]:
        """The loop's state after a step: agent, environment, streams and the values carried over."""
        loop: dict[str, Any] = {"sensory": self.sensory, "motiv": self.motiv, "error_s": self.error_s}
        loop.update(error_motiv=self.error_motiv, truth=self.light)
        return {
            "agent": self.agent.state_dict(),
            "env": self.env.state_dict(),
            "rng": self.rng.state_dict(),
            "loop": loop,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.env.load_state_dict(state["env"])
        self.rng.load_state_dict(state["rng"])
        loop = state["loop"]
        self.sensory, self.motiv = loop["sensory"], loop["motiv"]
        self.error_s, self.error_motiv = loop["error_s"], loop["error_motiv"]
        self.light = dict(loop["truth"])

    def step(self) -> dict[str, Tensor]:
        """One time step; returns its row of the trajectory (each value ``(A,)``)."""
        command, expected, error_m = self.agent.act()
        row = self._row(command, expected, error_m)
        self.sensory, self.light = self.env.step(command)
        self.motiv, self.error_s, self.error_motiv = self.agent.observe(self.sensory)
        return row

    def row(self) -> dict[str, Tensor] | Tensor:
        """:meth:`step` for the run loop; a fast step may give its row as one ``(A, K)`` tensor."""
        return self.step()

    def _row(self, command: Tensor, expected: Tensor, error_m: Tensor) -> dict[str, Tensor]:
        row = dict(zip(MOTOR, command.unbind(-1), strict=True))
        row.update(zip(SENSORY, self.sensory.unbind(-1), strict=True))
        row.update(self.light)
        row.update(zip(self.agent.motivation.variables, self.motiv.unbind(-1), strict=True))
        row.update(reward=expected, error_m=error_m, error_s=self.error_s, error_motiv=self.error_motiv)
        row.update(self.agent.disagreement())
        return row

    def run(
        self,
        steps: int,
        recorder: Recorder,
        progress: bool = True,
        start: int = 0,
        after: Callable[[int], bool] | None = None,
    ) -> None:
        """Steps ``start, ..., steps - 1`` into ``recorder``, with a progress bar on a terminal.

        ``after(steps done)`` is called after each step; the loop stops when it returns True.
        """
        bar = tqdm(total=steps, initial=start, unit="step", disable=(not progress) or None, mininterval=0.5)
        tuner = ThreadTuner.capped(threads := torch.get_num_threads(), self.most_threads)  # a ceiling
        began, shown = time.perf_counter(), 0.0
        try:
            for t in range(start, steps):
                recorder.record(tuner.step(self.row))
                bar.update(1)
                if not bar.disable and (now := time.perf_counter()) - shown > 0.5:
                    rate = self.agent.agents * (t + 1 - start) / (now - began)
                    bar.set_postfix_str(f"{rate:,.0f} agent-steps/s")
                    shown = now
                if after is not None and after(t + 1):
                    break
        finally:
            torch.set_num_threads(threads)  # the tuner's choice ends with the loop
        bar.close()
