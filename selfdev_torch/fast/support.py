"""What the fast path supports: a whitelist over the built parts and every config key they take.

The fast steps rely on facts about the parts. The prototype step
(:mod:`selfdev_torch.fast.prototype`): the predictors are stateless prototype memories and Πs
and Πmotiv hold the same inputs. The RLS step (:mod:`selfdev_torch.fast.rls`): the three
devices are RLS (stateless; ``P`` depends on the inputs alone). The neural step
(:mod:`selfdev_torch.fast.neural`): the three devices are Elman networks with ``bptt = 1`` or
MLPs, trained by the default Adam(W). All: the three devices are of one kind and the motivation
reads Πs's error. A part or key not listed here may break one of them, so it runs eagerly.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from selfdev_torch.actuation import Actuation, GridCandidates, RandomCandidates
from selfdev_torch.agent import Agent
from selfdev_torch.envs import LightScene, NoisyTV, SinusoidalLight
from selfdev_torch.envs.base import Environment
from selfdev_torch.motivation import Motivation
from selfdev_torch.predictors import GRU, LSTM, MLP, RLS, Elman, Prototype
from selfdev_torch.predictors.base import DEVICES
from selfdev_torch.reward import Reward
from selfdev_torch.types import ConfigError

COMPILE_VALUES = ("auto", "true", "false")
CACHE_ENV = "TORCHINDUCTOR_CACHE_DIR"

HYDRA = {"_target_", "_partial_"}
PROTOTYPE_KEYS = HYDRA | {"capacity", "k", "every", "rate", "ridge", "replace"}
MOTIVATION_KEYS = HYDRA | {
    "familiarity_window",
    "familiarity_bins",
    "stability_window",
    "stability_scale",
    "error_scale",
    "predictability_from",
    "extra",
    "learning_progress",
    "reward",
}
REWARD_KEYS = HYDRA | {"alpha", "functions", "extra"}
EXTRA = {"learning_progress", "novelty"}  # read Πs's error only (disagreement needs an ensemble Πs)
# warmup_moves acts only while a neural device warms up: a prototype never does
ACTUATION_KEYS = HYDRA | {
    "candidates",
    "horizon",
    "generator",
    "epsilon",
    "tie_tolerance",
    "reachable",
    "warmup_moves",
    "near_limits",
}
GENERATORS = (GridCandidates, RandomCandidates)
ENVIRONMENTS = (SinusoidalLight, LightScene, NoisyTV)  # the fast step calls their own step()
# Πs and Πmotiv share one neighbour search: their memories must fill and be searched alike
SHARED = ("capacity", "k", "every", "replace")
NEURAL = (Elman, GRU, LSTM, MLP)  # the neural step's predictors (fast/neural.py), bptt = 1
NEURAL_KEYS = HYDRA | {"hidden", "lr", "weight_decay", "optimizer", "bptt", "standardise", "inputs"}
NEURAL_KEYS |= {"replay", "replay_updates", "replay_batch", "warmup"}
NEURAL_KEYS |= {"betas", "eps", "clip", "context", "moments_window", "std_floor"}
RLS_KEYS = HYDRA | {"forgetting", "delta"}
FAST = (Prototype, RLS, *NEURAL)  # the predictors with a fast step, three of one kind
KEYS: dict[type, set[str]] = {Prototype: PROTOTYPE_KEYS, RLS: RLS_KEYS, MLP: NEURAL_KEYS | {"layers"}}
OPTIMIZERS = (torch.optim.Adam, torch.optim.AdamW)  # the default optimizer (optimizer: null)
# Adam's options the neural step implements, at these values (the default optimizer's)
ADAM_FLAGS = {"amsgrad": False, "maximize": False, "capturable": False, "differentiable": False}


def cache_dir() -> Path:
    """Inductor's persistent cache (its FX graph and AOTAutograd caches, on by default in torch
    2.x), where ``compile=true`` keeps its kernels: ``$TORCHINDUCTOR_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/selfdev_torch/inductor`` (``~/.cache/...``), set here on the import of
    :mod:`selfdev_torch.fast`: before torch (which building an optimizer imports) picks its own
    default in ``/tmp``, which a reboot clears."""
    if CACHE_ENV not in os.environ:
        home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        os.environ[CACHE_ENV] = str(home / "selfdev_torch" / "inductor")
    return Path(os.environ[CACHE_ENV])


def compile_mode(cfg: DictConfig) -> str:
    """``compile``: ``auto`` (the fast path where supported), ``true`` or ``false`` (eager)."""
    value = cfg.get("compile", "auto")
    text = {True: "true", False: "false"}.get(value, value) if isinstance(value, bool) else value
    if text not in COMPILE_VALUES:
        raise ConfigError("compile", f"must be one of {', '.join(COMPILE_VALUES)}; got {value!r}")
    return text


def unsupported(cfg: DictConfig, agent: Agent, env: Environment) -> str | None:
    """``None`` if the fast step implements this run exactly, else ``"<part> <why>"``."""
    checks = (_agent(agent), _predictors(cfg, agent), _motivation(cfg, agent), _actuation(cfg, agent))
    reason = next((r for r in checks if r), None)
    if reason is None and type(env) not in ENVIRONMENTS:
        reason = f"env {type(env).__name__} is not one of {_names(ENVIRONMENTS)}"
    return reason


def _agent(agent: Agent) -> str | None:
    return None if type(agent) is Agent else f"agent {type(agent).__name__} is not Agent"


def kind(agent: Agent) -> str:
    """Which fast step a supported run takes: ``"prototype"``, ``"rls"`` or ``"neural"``."""
    m = agent.predictors.m
    return "neural" if isinstance(m, NEURAL) else "rls" if isinstance(m, RLS) else "prototype"


def _predictors(cfg: DictConfig, agent: Agent) -> str | None:
    m = type(agent.predictors.m)
    for name, predictor in zip(DEVICES, agent.predictors, strict=True):
        key, node = _predictor_node(cfg, name)
        own = type(predictor)
        if own not in FAST:
            return f"{key} {own.__name__} has no fast step (only {_names(FAST)})"
        if own is not m:
            return f"{key} {own.__name__} differs from Πm's {m.__name__} (a fast step takes three alike)"
        extra = _extra_keys(node, KEYS.get(own, NEURAL_KEYS))
        if extra:
            return f"{key} key {extra} is not implemented there"
    if m in NEURAL:
        return _neural(cfg, agent)
    return _prototype(agent) if m is Prototype else None


def _prototype(agent: Agent) -> str | None:
    """The prototype step's condition: Πs's and Πmotiv's memories alike."""
    s, motiv = agent.predictors.s, agent.predictors.motiv
    for field in SHARED:
        if getattr(s, field) != getattr(motiv, field):
            return f"predictors {field} differs between Πs and Πmotiv (their neighbour search is shared)"
    return None


def _neural(cfg: DictConfig, agent: Agent) -> str | None:
    """The neural step's conditions: ``bptt = 1``, the default Adam(W)."""
    for name, predictor in zip(DEVICES, agent.predictors, strict=True):
        key, node = _predictor_node(cfg, name)
        if getattr(predictor, "bptt", 1) != 1:
            return f"{key} bptt={predictor.bptt} is not implemented there (only 1)"
        optimizer = predictor.optimizer
        group = optimizer.param_groups[0]
        if type(optimizer) not in OPTIMIZERS or node.get("optimizer") is not None:
            name = type(optimizer).__name__
            return f"{key} optimizer {name} is not implemented there (only the default Adam)"
        if any(group.get(flag, value) != value for flag, value in ADAM_FLAGS.items()):
            return f"{key} optimizer options are not the default Adam's"
        decoupled = group.get("decoupled_weight_decay", type(optimizer) is torch.optim.AdamW)
        if group["weight_decay"] != 0 and not decoupled:
            return f"{key} optimizer weight_decay without decoupling is not implemented there"
    return None


def _motivation(cfg: DictConfig, agent: Agent) -> str | None:
    motivation = agent.motivation
    if type(motivation) is not Motivation or type(motivation.reward) is not Reward:
        return f"motivation {type(motivation).__name__} is not Motivation with a Reward"
    extra = _extra_keys(cfg.motivation, MOTIVATION_KEYS) or _extra_keys(cfg.motivation.reward, REWARD_KEYS)
    if extra:
        return f"motivation key {extra} is not implemented there"
    unknown = sorted(set(motivation.extra) - EXTRA)
    if unknown:
        return f"motivation extra variable {unknown[0]} is not implemented there"
    if motivation.predictability_from != "error":
        return f"motivation predictability_from={motivation.predictability_from} is not implemented there"
    return None


def _actuation(cfg: DictConfig, agent: Agent) -> str | None:
    actuation = agent.actuation
    if type(actuation) is not Actuation:
        return f"actuation {type(actuation).__name__} is not Actuation"
    extra = _extra_keys(cfg.actuation, ACTUATION_KEYS)
    if extra:
        return f"actuation key {extra} is not implemented there"
    if type(actuation.generator) not in GENERATORS:
        return f"actuation generator {type(actuation.generator).__name__} is not one of {_names(GENERATORS)}"
    return None


def _predictor_node(cfg: DictConfig, name: str) -> tuple[str, Any]:
    own = OmegaConf.select(cfg, f"predictors.{name}")
    return (f"predictors.{name}", own) if own is not None else ("predictor", cfg.predictor)


def _extra_keys(node: Any, allowed: set[str]) -> str | None:
    keys = {str(key) for key in node} if isinstance(node, DictConfig) else set()
    extra = sorted(keys - allowed)
    return extra[0] if extra else None


def _names(classes: tuple[type, ...]) -> str:
    return ", ".join(c.__name__ for c in classes)
