"""The house rules on the code's shape: thin scripts that all answer --help, no package module
over 450 lines, and every reference in the project to a file the project ships (the design doc's
sections cited by title exist)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted((ROOT / "scripts").glob("*.py"))
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def tracked_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False)
    names = listed.stdout.split() if listed.returncode == 0 else []
    paths = [ROOT / n for n in names] or [p for p in ROOT.rglob("*") if ".venv" not in p.parts]
    text = {".py", ".md", ".yaml", ".toml", ".txt", ".cfg", ""}
    return [p for p in paths if p.is_file() and p.suffix in text and p.stat().st_size < 500_000]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_scripts_are_thin_and_answer_help(path, monkeypatch, capsys):
    assert len(path.read_text().splitlines()) <= 200
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, path.stem, module)
    spec.loader.exec_module(module)
    monkeypatch.setattr(sys, "argv", [path.name, "--help"])
    with pytest.raises(SystemExit) as exit_:
        module.main()
    assert exit_.value.code in (0, None)
    assert capsys.readouterr().out.startswith("usage:")


def test_no_package_module_over_450_lines():
    long = {
        str(p.relative_to(ROOT)): n
        for p in (ROOT / "selfdev_torch").rglob("*.py")
        if (n := len(p.read_text().splitlines())) > 450
    }
    assert not long


def test_references_point_to_files_the_project_ships():
    unshipped = ("DESIGN" + ".md", "../" + "shared")  # spelled apart: this file must not match itself
    for path in tracked_files():
        text = path.read_text(errors="ignore")
        assert not any(name in text for name in unshipped), path


def test_cited_sections_of_the_design_doc_exist():
    headings = {
        line.lstrip("#").strip() for line in ARCHITECTURE.read_text().splitlines() if line.startswith("#")
    }
    cited = set()
    for path in tracked_files():
        for match in re.finditer(
            r'docs/architecture\.md[,:]?\s*(?:#\s*)?((?:"[^"\n]+"(?:,?\s*(?:and\s*)?)?)+)',
            path.read_text(errors="ignore"),
        ):
            cited |= set(re.findall(r'"([^"\n]+)"', match.group(1)))
    assert cited and cited <= headings, cited - headings
