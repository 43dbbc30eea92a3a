"""scripts/evaluate_predictors.py and scripts/compare_predictors.py end to end, in subprocesses
and through their ``main`` here, on tiny budgets: well-formed outputs, reproducible scores, a
replay that reconstructs the recorded stream exactly, --from-runs and --multirun agreeing with
in-process runs, and --help.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch

from selfdev_torch import comparison, comparison_report, stats

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ROOT / "scripts"


def load_script(name: str):
    """scripts/<name>.py as a module (the scripts import only the package: no path to add)."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


compare_predictors = load_script("compare_predictors")
evaluate_predictors = load_script("evaluate_predictors")

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}  # tiny tensors: extra threads only contend
STEPS, SEEDS = 30, 2
PREDICTORS = ("prototype", "elman")
EXPERIMENTS = ("familiarity", "light_stability")
DEVICES = ("m", "s", "motiv")


def script(name: str, *args, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPTS / f"{name}.py"), *map(str, args)]
    return subprocess.run(command, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)


def here(module, args: list, cwd: Path) -> str:
    """A script's ``main(args)`` in this process, from ``cwd``, ending well; its stdout."""
    threads = torch.get_num_threads()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(io.StringIO()) as stdout:
        try:
            module.main([str(a) for a in args])
        except SystemExit as exit_:
            assert exit_.code in (None, 0), exit_.code
    torch.set_num_threads(threads)
    return stdout.getvalue()


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def table_rows(markdown: str, header_start: str) -> list[list[str]]:
    """The body rows of the markdown table whose header begins with ``header_start``."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    assert set(lines[start + 1].replace("|", "")) == {"-"}
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split(" | ")])
    return rows


# --- compare_predictors ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> Path:
    """One in-process comparison: 2 predictors × 2 experiments × 2 seeds × 30 steps."""
    out = tmp_path_factory.mktemp("compare") / "cmp"
    args = ["--predictors", *PREDICTORS, "--experiments", *EXPERIMENTS]
    args += ["--seeds", SEEDS, "--seed", 3, "--steps", STEPS, "--out", out]
    stdout = here(compare_predictors, args, cwd=out.parent)
    assert "| experiment | predictor | device |" in stdout
    assert sorted(p.name for p in out.parent.iterdir()) == ["cmp"]  # nothing beside --out
    return out


def test_compare_writes_run_folders(compared):
    for experiment in EXPERIMENTS:
        for predictor in PREDICTORS:
            folder = compared / "runs" / experiment / predictor
            for name in ("trajectory.npz", "metrics.json", ".hydra/config.yaml", ".hydra/overrides.yaml"):
                assert (folder / name).is_file(), folder / name
            metrics = json.loads((folder / "metrics.json").read_text())
            assert (metrics["agents"], metrics["steps"]) == (SEEDS, STEPS)


def test_compare_csv(compared):
    rows = read_csv(compared / "comparison.csv")
    assert list(rows[0]) == comparison_report.CSV_COLUMNS
    assert len(rows) == len(EXPERIMENTS) * len(PREDICTORS) * len(DEVICES)
    keys = {(r["experiment"], r["predictor"], r["device"]) for r in rows}
    assert keys == {(e, p, d) for e in EXPERIMENTS for p in PREDICTORS for d in DEVICES}
    for row in rows:
        assert (row["seeds"], row["steps"], row["overrides"]) == (str(SEEDS), str(STEPS), "")
        values = [float(row[c]) for c in comparison_report.CSV_COLUMNS[6:]]
        assert np.isfinite(values).all(), row
        assert 0 <= float(row["P"]) <= 1 and float(row["agent_steps_per_s"]) > 0
    curves = read_csv(compared / "curves.csv")
    assert len(curves) == len(rows) * (STEPS - 1)
    assert {int(r["step"]) for r in curves} == set(range(1, STEPS))


def test_compare_final_errors_are_the_runs_own(compared):
    """The final error over seeds equals metrics.json's final (last 10%, all agents) of the run."""
    for row in read_csv(compared / "comparison.csv"):
        folder = compared / "runs" / row["experiment"] / row["predictor"]
        final = json.loads((folder / "metrics.json").read_text())["final"]
        assert float(row["final_error"]) == pytest.approx(final[f"error_{row['device']}"], abs=1e-6)
        assert float(row["P"]) == pytest.approx(final["P"], abs=1e-6)


def test_compare_markdown_and_figure(compared):
    import matplotlib.image

    text = (compared / "comparison.md").read_text()
    errors = table_rows(text, "| experiment | predictor | device |")
    assert len(errors) == len(EXPERIMENTS) * len(PREDICTORS) * len(DEVICES)
    assert all(len(r) == 7 and "±" in r[5] for r in errors)
    motivation = table_rows(text, "| experiment | predictor | seeds | P |")
    assert len(motivation) == len(EXPERIMENTS) * len(PREDICTORS)
    assert all(len(r) == 10 for r in motivation)
    image = matplotlib.image.imread(compared / "comparison.png")
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 600
    assert image.std() > 0  # not blank


def test_from_runs_reproduces_the_tables(compared):
    out = compared.parent / "again"
    ok(script("compare_predictors", "--from-runs", compared / "runs", "--out", out, cwd=compared.parent))
    for name in ("comparison.md", "comparison.csv", "curves.csv"):
        assert (out / name).read_bytes() == (compared / name).read_bytes(), name
    assert not (out / "runs").exists()


@pytest.mark.slow  # a Hydra multirun of the script's jobs: ~7 s, more under load
def test_multirun_equals_the_population_run(compared):
    """--multirun (one job per seed, agents=1) gives the numbers of seeds run as agents."""
    out = compared.parent / "multirun"
    args = ["--multirun", "--predictors", "prototype", "--experiments", "familiarity", "--seeds", SEEDS]
    ok(script("compare_predictors", *args, "--seed", 3, "--steps", STEPS, "--out", out, cwd=out.parent))
    for seed in (3, 4):
        assert (out / "runs" / "familiarity" / "prototype" / f"seed={seed}" / "trajectory.npz").is_file()
    population = {
        r["device"]: r
        for r in read_csv(compared / "comparison.csv")
        if (r["experiment"], r["predictor"]) == ("familiarity", "prototype")
    }
    rows = read_csv(out / "comparison.csv")
    assert len(rows) == len(DEVICES)
    for row in rows:
        for column in comparison_report.CSV_COLUMNS[4:-1]:
            assert float(row[column]) == pytest.approx(float(population[row["device"]][column]), abs=1e-5)


# --- evaluate_predictors ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def evaluated(compared) -> tuple[Path, Path]:
    """The familiarity runs (prototype and elman) replayed twice, side by side: by the script in a
    subprocess and by its ``main`` here (one torch import less)."""
    args = [compared / "runs" / "familiarity", "--predictors", *PREDICTORS, "last_value:", "--out"]
    outs = [compared.parent / "eval1", compared.parent / "eval2"]
    with ThreadPoolExecutor(1) as pool:
        result = pool.submit(script, "evaluate_predictors", *args, outs[0], cwd=compared.parent)
        stdout = here(evaluate_predictors, [*args, outs[1]], cwd=compared.parent)
        for text in (ok(result.result()).stdout, stdout):
            assert "| run | predictor | device |" in text
    return outs[0], outs[1]


def test_prequential_outputs(evaluated, compared):
    out, _ = evaluated
    rows = read_csv(out / "prequential.csv")
    assert list(rows[0]) == ["run", "predictor", "device", "agent", "seed", "step", "error"]
    predictors = ("recorded", *PREDICTORS, "last_value")
    runs = [str(compared / "runs" / "familiarity" / p) for p in sorted(PREDICTORS)]
    assert len(rows) == len(runs) * len(predictors) * len(DEVICES) * SEEDS * (STEPS - 1)
    assert [r["run"] for r in rows[:: len(rows) // 2]] == runs
    assert {r["predictor"] for r in rows} == set(predictors)
    assert {(r["agent"], r["seed"]) for r in rows} == {("0", "3"), ("1", "4")}
    assert {int(r["step"]) for r in rows} == set(range(1, STEPS))
    summary = read_csv(out / "summary.csv")
    assert list(summary[0]) == evaluate_predictors.SUMMARY_COLUMNS
    assert len(summary) == len(runs) * len(predictors) * len(DEVICES)
    table = table_rows((out / "summary.md").read_text(), "| run | predictor | device |")
    assert len(table) == len(summary) and all(len(r) == 7 for r in table)


def test_prequential_is_reproducible(evaluated):
    first, second = evaluated
    for name in ("prequential.csv", "summary.csv", "summary.md"):
        assert (first / name).read_bytes() == (second / name).read_bytes(), name


@pytest.mark.parametrize("predictor", PREDICTORS)
def test_replay_reproduces_the_recorded_errors(evaluated, compared, predictor):
    """A predictor replayed on a trajectory it recorded makes the errors the run logged."""
    folder = compared / "runs" / "familiarity" / predictor
    trajectory = np.load(folder / "trajectory.npz")
    errors: dict[str, np.ndarray] = {d: np.zeros((SEEDS, STEPS - 1)) for d in DEVICES}
    for r in read_csv(evaluated[0] / "prequential.csv"):
        if r["run"] == str(folder) and r["predictor"] == predictor:
            errors[r["device"]][int(r["agent"]), int(r["step"]) - 1] = float(r["error"])
    for device in DEVICES:
        recorded = trajectory[f"error_{device}"]
        assert (recorded[:, 0] == 1.0).all()  # row 0: nothing predicted yet
        np.testing.assert_allclose(errors[device], recorded[:, 1:], rtol=0, atol=1e-6, err_msg=device)


def test_pool_summarises_all_runs_together(compared, in_process, tmp_path, capsys):
    args = [compared / "runs" / "familiarity", "--predictors", "last_value", "--devices", "s"]
    assert in_process(evaluate_predictors, *args, "--pool", "--out", tmp_path / "out") == 0
    rows = read_csv(tmp_path / "out" / "summary.csv")
    assert [(r["run"], r["predictor"], r["device"], r["agents"]) for r in rows] == [
        ("all", "recorded", "s", str(2 * SEEDS)),
        ("all", "last_value", "s", str(2 * SEEDS)),
    ]
    # the folder holds the runs of two predictors: pooled, but not silently
    assert (
        "--pool: the runs differ in more than their seeds (predictors Elman, Prototype"
        in capsys.readouterr().err
    )


def test_a_failed_run_is_listed_and_exits_3(in_process, tmp_path):
    """A run that meets a NaN leaves a folder without trajectory; the others are compared."""
    args = ["--predictors", "elman:lr=1e30,warmup=0", "last_value", "--experiments", "familiarity"]
    out = tmp_path / "out"
    assert in_process(compare_predictors, *args, "--seeds", 1, "--steps", 20, "--out", out) == 3
    assert {r["predictor"] for r in read_csv(out / "comparison.csv")} == {"last_value"}
    text = (out / "comparison.md").read_text()
    assert "## Failed or incomplete runs" in text and "familiarity / elman:lr=1e30,warmup=0" in text


# --- help, mistakes and the shared helpers -----------------------------------------------------


@pytest.fixture
def in_process(tmp_path, monkeypatch):
    """Calls a script's ``main(argv)`` here, from an empty folder; returns its exit status."""
    import torch

    monkeypatch.chdir(tmp_path)
    threads = torch.get_num_threads()

    def call(module, *argv) -> int:
        try:
            module.main([str(a) for a in argv])
        except SystemExit as exit_:
            return 0 if exit_.code is None else exit_.code
        return 0

    yield call
    torch.set_num_threads(threads)


@pytest.mark.parametrize("module", [evaluate_predictors, compare_predictors], ids=lambda m: m.__name__)
def test_help_lists_every_option(module, in_process, capsys, tmp_path):
    assert in_process(module, "--help") == 0
    text = capsys.readouterr().out
    options = [s for action in module.parser()._actions for s in action.option_strings]
    assert len(options) > 5
    for option in options:
        assert option in text, option
    for predictor in comparison.options("predictor"):  # the options of conf/predictor/, generically
        assert predictor in text
    assert not list(tmp_path.iterdir())


BAD = [
    (compare_predictors, ["--predictors", "nope"], "--predictors nope"),
    (compare_predictors, ["--predictors", "elman:hidden=0"], "predictor.hidden"),
    (compare_predictors, ["--override", "agents=3"], "--seeds"),
    (compare_predictors, ["--override", "actuation.horizon=1,2"], "--multirun"),
    (evaluate_predictors, [".", "--predictors", "elman:foo=1"], "predictor.foo"),
    (evaluate_predictors, ["nowhere"], "nowhere"),
]


@pytest.mark.parametrize(("module", "args", "expected"), BAD, ids=[" ".join(b[1]) for b in BAD])
def test_mistakes_end_with_one_line_and_no_files(module, args, expected, in_process, capsys, tmp_path):
    assert in_process(module, *args, "--out", tmp_path / "out") == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines
    assert not list(tmp_path.iterdir())


def test_t_quantiles_and_intervals():
    table = {1: 12.706205, 2: 4.302653, 3: 3.182446, 4: 2.776445, 9: 2.262157, 10: 2.228139, 30: 2.042272}
    for df, value in table.items():
        assert stats.t_quantile(df) == pytest.approx(value, abs=1e-6)
    assert stats.t_quantile(1000) == pytest.approx(1.962339, abs=1e-6)
    mean, ci = stats.mean_ci(np.array([1.0, 3.0]))
    assert (mean, ci) == (2.0, pytest.approx(12.706205, abs=1e-6))  # t_{0.975,1} · √2 / √2
    mean, ci = stats.mean_ci(np.array([[0.5, 1.0]]))  # one seed: no interval
    assert mean.tolist() == [0.5, 1.0] and np.isnan(ci).all()
    assert stats.area(np.array([1.0, 2.0, 3.0])) == 4.0


def test_wilson_interval():
    """Hand values: 5 of 10 -> (0.2366, 0.7634); the ends stay inside [0, 1] and are exact."""
    low, high = stats.wilson_interval(5, 10)
    assert (low, high) == (pytest.approx(0.236593, abs=1e-6), pytest.approx(0.763407, abs=1e-6))
    assert stats.wilson_interval(0, 10) == (0.0, pytest.approx(0.277533, abs=1e-6))
    assert stats.wilson_interval(8, 8) == (pytest.approx(0.675592, abs=1e-6), 1.0)
    assert all(np.isnan(stats.wilson_interval(0, 0)))
    with pytest.raises(ValueError):
        stats.wilson_interval(3, 2)


def test_predictor_specs():
    spec = comparison.parse_spec("elman:hidden=24,optimizer={_target_:torch.optim.Adam,lr:0.01}")
    assert spec.overrides() == [
        "predictor=elman",
        "predictor.hidden=24",
        "predictor.optimizer={_target_:torch.optim.Adam,lr:0.01}",
    ]
    assert spec.label == "elman:hidden=24,optimizer={_target_:torch.optim.Adam,lr:0.01}"
    assert comparison.parse_spec("prototype:+foo=1,~ridge").overrides() == [
        "predictor=prototype",
        "+predictor.foo=1",
        "~predictor.ridge",
    ]
    assert comparison.parse_spec("last_value:").label == "last_value"
