"""Python defaults equal the yaml: for every config file of conf/ naming a ``_target_``, each
argument the file sets that also has a default in the target's signature has the same value, so
that building a part in Python gives what the config gives."""

from __future__ import annotations

import inspect
from pathlib import Path

import hydra
import pytest
from omegaconf import DictConfig, OmegaConf

CONF = Path(__file__).resolve().parent.parent / "conf"


def targets():
    """``(file, key path, node)`` of every node with a ``_target_`` in the group files of conf/."""
    found = []

    def visit(node, where, path):
        if isinstance(node, DictConfig):
            if "_target_" in node:
                found.append((where, path or "<root>", node))
            for key in node:
                visit(node[key], where, f"{path}.{key}" if path else str(key))

    for file in sorted(CONF.glob("*/*.yaml")):
        cfg = OmegaConf.load(file)
        visit(cfg, str(file.relative_to(CONF)), "")
    return found


def plain(value):
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


@pytest.mark.parametrize("where, path, node", targets(), ids=lambda v: v if isinstance(v, str) else "")
def test_python_defaults_equal_the_yaml(where, path, node):
    target = hydra.utils.get_object(node._target_)
    parameters = inspect.signature(target).parameters
    for key in node:
        if key.startswith("_") or key not in parameters:
            continue
        default = parameters[key].default
        if default is inspect.Parameter.empty or OmegaConf.is_config(node[key]):
            continue
        message = f"{where} {path}.{key}: yaml {node[key]!r}, Python {default!r}"
        assert plain(default) == plain(node[key]), message
