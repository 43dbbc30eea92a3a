"""What the predictor comparisons (``scripts/evaluate_predictors.py``, ``scripts/compare_predictors.py``)
share: predictor specs, error-curve scores, formatting and finding run folders.

- **Predictor specs.** A predictor is named on the command line as an option of
  ``conf/predictor/`` with optional overrides of its arguments::

      NAME                       e.g. elman
      NAME:KEY=VALUE[,KEY=VALUE] e.g. elman:hidden=24,lr=0.05

  which composes as the Hydra overrides ``predictor=NAME predictor.KEY=VALUE ...``. Values
  are Hydra override values, so lists and dicts work (commas inside brackets or quotes do not
  split): ``"elman:optimizer={_target_:torch.optim.Adam,_partial_:true,lr:0.01}"``. A key
  written ``+KEY=VALUE`` adds an argument the option's file does not set, ``~KEY`` removes one.
  The spec's label (in tables, CSV files and figure legends) is the spec as written, without
  spaces.
- **Statistics** (:mod:`selfdev_torch.stats`): 95% confidence intervals over ``n`` seeds
  (agents) are ``mean ± t·sd/√n``; for ``n = 1`` the half-width is NaN, written ``nan`` in CSV
  files and left out (no ``±``) in tables.
- **Error curves.** Row ``t`` of a trajectory's ``error_*`` arrays is the error made in
  predicting ``M(t)``, ``S(t)``, ``Motiv(t)`` from ``SM(t−1)``; row 0 holds 1 by convention
  (nothing was predicted), so every score here uses rows ``1 … T−1``. The *final* error is the
  mean over the last ``max(1, T // 10)`` rows, as ``metrics.json``'s ``final``; the *area under
  the error curve* (AUC) is the trapezoidal integral over rows ``1 … T−1`` with a step of 1
  (units: error × steps).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from selfdev_torch.config import CONF
from selfdev_torch.types import ConfigError

DEVICE_NAMES = {"m": "Πm", "s": "Πs", "motiv": "Πmotiv"}


def options(group: str) -> list[str]:
    """The options of a config group, from the files in ``conf/<group>/``."""
    return sorted(path.stem for path in (CONF / group).glob("*.yaml"))


# --- predictor specs -------------------------------------------------------------------------


@dataclass(frozen=True)
class PredictorSpec:
    """An option of ``conf/predictor/`` and overrides of its arguments (see the module doc)."""

    name: str
    params: tuple[tuple[str, str | None], ...] = ()

    @property
    def label(self) -> str:
        if not self.params:
            return self.name
        return f"{self.name}:{','.join(k if v is None else f'{k}={v}' for k, v in self.params)}"

    def overrides(self, group: str = "predictor") -> list[str]:
        """The Hydra overrides of this spec, e.g. ``predictor=elman predictor.hidden=24``."""
        out = [f"{group}={self.name}"]
        for key, value in self.params:
            sign, bare = (key[0], key[1:]) if key[0] in "+~" else ("", key)
            out.append(f"{sign}{group}.{bare}" + ("" if value is None else f"={value}"))
        return out


def split_top_level(text: str, separator: str = ",") -> list[str]:
    """``text`` split at ``separator`` outside brackets, braces, parentheses and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "[{(":
            depth += 1
        elif char in "]})":
            depth -= 1
        elif char == separator and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def parse_spec(text: str, allowed: Sequence[str] | None = None) -> PredictorSpec:
    """``"elman:hidden=24,lr=0.05"`` → ``PredictorSpec("elman", (("hidden", "24"), ("lr", "0.05")))``."""
    allowed = options("predictor") if allowed is None else allowed
    name, _, rest = text.strip().partition(":")
    if name not in allowed:
        raise ConfigError(f"--predictors {text}", f"no such option {name!r}; allowed: {', '.join(allowed)}")
    params = []
    for item in split_top_level(rest) if rest.strip() else []:
        key, equals, value = item.strip().partition("=")
        key = key.strip()
        if not re.fullmatch(r"[+~]?[A-Za-z_][\w.]*", key) or (not equals and not key.startswith("~")):
            raise ConfigError(
                f"--predictors {text}", f"cannot parse {item!r}: expected KEY=VALUE (or +KEY=VALUE, ~KEY)"
            )
        params.append((key, value.strip() if equals else None))
    return PredictorSpec(name, tuple(params))


def folder_name(label: str) -> str:
    """A predictor label as a folder name: characters other than ``A-Za-z0-9._=-`` become ``_``."""
    return re.sub(r"[^A-Za-z0-9._=-]", "_", label)


# --- formatting ------------------------------------------------------------------------------


def number(value: float, digits: int = 9) -> str:
    """A float for a CSV file: ``digits`` significant digits (9 round-trips float32), or ``nan``."""
    return "nan" if not np.isfinite(value) else f"{float(value):.{digits}g}"


def with_ci(mean: float, ci: float, decimals: int = 4) -> str:
    """``"0.0123 ± 0.0045"``; without the ``±`` when the CI is undefined (one seed)."""
    if not np.isfinite(ci):
        return f"{mean:.{decimals}f}"
    return f"{mean:.{decimals}f} ± {ci:.{decimals}f}"


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A GitHub-flavoured markdown table (``|`` in cells escaped)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(cell).replace("|", "\\|") for cell in row) + " |")
    return "\n".join(lines) + "\n"


# --- run folders -----------------------------------------------------------------------------


def run_folders(paths: Iterable[Path], require_trajectory: bool = True) -> list[Path]:
    """The run folders in ``paths``: each path is a run folder, a ``trajectory.npz``, or a folder
    searched recursively for run folders (holding ``.hydra/config.yaml``, and ``trajectory.npz``
    when ``require_trajectory``). In the order given, each folder's finds sorted by path."""
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_file() and path.suffix == ".npz":
            found.append(path.parent)
        elif (path / ".hydra" / "config.yaml").is_file() or (path / "trajectory.npz").is_file():
            found.append(path)
        elif path.is_dir():
            if require_trajectory:
                hits = [p.parent for p in path.rglob("trajectory.npz")]
            else:
                hits = [p.parent.parent for p in path.rglob("config.yaml") if p.parent.name == ".hydra"]
            found.extend(sorted(hits, key=lambda p: p.as_posix()))
        else:
            raise ConfigError(str(path), "no such run folder or trajectory.npz")
    unique = list(dict.fromkeys(found))
    if not unique:
        raise ConfigError(", ".join(map(str, paths)), "no run folder (with trajectory.npz) found")
    return unique
