"""Shared fixtures: the real config of conf/, composed with Hydra's compose API and shrunk."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

# before torch loads OpenMP: a thread waiting at a barrier sleeps instead of spinning. On a busy
# 2-core machine the spinning of a 2-thread test burnt the CPU its partner thread waited for: the
# thread-count trajectory test took 4.7-17 s of CPU spinning, 2.9-3.0 s sleeping (same results)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import torch  # noqa: E402
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

CONF = Path(__file__).resolve().parent.parent / "conf"

if os.environ.get("PYTEST_XDIST_WORKER"):  # a pytest-xdist worker (`pytest -n 2`): one process a
    torch.set_num_threads(1)  # core, so a second intra-op thread in each only contends


_COMPOSED: dict[tuple, DictConfig] = {}


def composed(real: Callable, conf: str, name: str, overrides, with_hydra: bool = False) -> DictConfig:
    """``real(name, overrides)``'s config, composed once a session for each folder ``conf`` and
    command line (Hydra takes ~0.3 s a compose, and many tests compose one command line again, e.g.
    an eager and a fast run of it); a copy each call (~5 ms). A failing compose raises each time.
    Measured in one default run: 113 of 410 composes were repeats, about 20 s of its 437 s CPU."""
    key = (conf, name, tuple(overrides or ()), with_hydra)
    if key not in _COMPOSED:
        _COMPOSED[key] = real(name, overrides=list(key[2]), return_hydra_config=with_hydra)
    return copy.deepcopy(_COMPOSED[key])


@pytest.fixture(scope="session", autouse=True)
def _compose_once():
    """The package's ``compose_config`` through ``composed`` too: its own checks and error
    messages run each call, Hydra's compose once per command line."""
    from selfdev_torch import config

    real = config.compose

    def once(config_name=None, overrides=None, return_hydra_config=False):
        return composed(real, str(config.CONF), config_name, overrides, return_hydra_config)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(config, "compose", once)
        yield


def compose_config(*overrides: str, steps: int = 20, agents: int = 2) -> DictConfig:
    """The config of ``conf/`` with command-line ``overrides``, shrunk to ``steps`` and ``agents``.

    The sizes are set after composing, so they win over any experiment preset.
    """
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = composed(compose, str(CONF), "config", overrides)
    cfg.steps, cfg.agents = steps, agents
    return cfg


@pytest.fixture
def make_cfg() -> Callable[..., DictConfig]:
    """``make_cfg("predictor=elman", steps=50, agents=1)``: a small real config."""
    return compose_config


def _single_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def one_thread():
    """One CPU thread, restored after: fastest for the tiny per-step tensors (the app's default
    ``threads: 1``) and steady on a busy 2-core machine, where extra threads only contend."""
    yield from _single_thread()


@pytest.fixture(scope="module")
def one_thread_module():
    """``one_thread`` for a whole module (its module-scoped fixtures run on one thread too)."""
    yield from _single_thread()


@pytest.fixture
def app_here(monkeypatch, capsys) -> Callable[[list[str], Path], subprocess.CompletedProcess]:
    """``app_here(args, cwd)``: ``selfdev-run args`` as the console script's function (cli.main) in
    this process, from ``cwd``; its exit status, stdout and stderr as a subprocess's. A subprocess
    costs ~3 s of importing torch: tests keep one where the process itself is the point."""
    from selfdev_torch import cli

    threads = torch.get_num_threads()

    def call(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
        monkeypatch.chdir(cwd)
        monkeypatch.setattr(sys, "argv", ["selfdev-run"])
        capsys.readouterr()
        status: int | str | None = 0
        try:
            cli.main(list(args))
        except SystemExit as exit_:
            status = exit_.code
        out, err = capsys.readouterr()
        if isinstance(status, str):  # SystemExit("message"): Python prints it and exits 1
            status, err = 1, err + status + "\n"
        return subprocess.CompletedProcess(args, status or 0, out, err)

    yield call
    torch.set_num_threads(threads)
