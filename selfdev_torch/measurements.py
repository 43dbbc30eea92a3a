"""``measurements.json``: for every claim of the paper the figures support, the numbers measured on
the runs, the criterion and the verdict; and what the figures chose (fig 12's window, fig 13's
maxima). Updated experiment by experiment: those measured now replace their entries, the others
keep theirs (each run's entry names the command that made it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from selfdev_torch.analysis import AVERAGE_WINDOW, jsonable
from selfdev_torch.experiments import EXPERIMENTS, measure
from selfdev_torch.outputs import write_atomic
from selfdev_torch.runs import Run


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(path)


def measurements(runs: list[Run], extra: dict[str, Any], out: Path, command: str) -> dict[str, Any]:
    """The runs, every claim of their experiments with its numbers, and the figures' choices."""
    claims = {}
    for run in runs:
        for claim in measure(run.name, run.trajectory, run.scene):
            claims[claim.key] = claim.as_dict()
    return {
        "command": command,
        "average_window": AVERAGE_WINDOW,
        "runs": {
            run.name: {
                "folder": _relative(run.folder, out),
                "agents": run.agents,
                "steps": run.steps,
                "seed": run.seed,
                "figures": list(EXPERIMENTS[run.name].figures),
                "command": command,
            }
            for run in runs
        },
        "claims": claims,
        "figures": jsonable(extra),
    }


def merged(path: Path, new: dict[str, Any]) -> dict[str, Any]:
    """``new`` over the ``measurements.json`` already at ``path``, experiment by experiment."""
    if not path.is_file():
        return new
    old = json.loads(path.read_text())
    replaced = {key for name in new["runs"] for key in EXPERIMENTS[name].figures}
    keep = {name: info for name, info in old.get("runs", {}).items() if name not in new["runs"]}
    claims = {k: c for k, c in old.get("claims", {}).items() if c.get("figure") not in replaced}
    figures = {k: v for k, v in old.get("figures", {}).items() if k not in replaced}
    return {
        "command": new["command"],
        "average_window": new["average_window"],
        "runs": {**keep, **new["runs"]},
        "claims": {**claims, **new["claims"]},
        "figures": {**figures, **new["figures"]},
    }


def write(path: Path, new: dict[str, Any]) -> None:
    """Merges ``new`` into ``path`` and writes it atomically (a temporary file, then a rename)."""
    text = json.dumps(merged(path, new), indent=1) + "\n"
    write_atomic(path, lambda f: f.write(text.encode()))
