"""``sweep``: grid parsing, the atomic output folder, and the rows against direct replays.

The replays run on the bundled 1.37 s fixture (each takes a few seconds), so the grids are
tiny. Every number is checked against an independent computation (a direct
``replay``/``summarize`` call, a physical ordering, or another code path), never against
hard-coded forces: the engine's numbers may change.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from dsec_replay.analysis import AnalyzeOptions
from dsec_replay.errors import OutputExistsError, UsageError
from dsec_replay.loading import load_run
from dsec_replay.outputs import MARKER
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.counterfactual import replay
from dsec_replay.sim.evaluate import summarize
from dsec_replay.sweep import (
    MAX_RUNS,
    RESULT_COLUMNS,
    ParamSpec,
    SweepResult,
    coerce_grid,
    combinations,
    parse_grid,
    run_sweep,
    staged_output,
    sweepable_params,
    time_at_bound_s,
)
from dsec_replay_cli.app import app

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"
GRID = {"contact_force_fraction": [0.2, 0.6]}
runner = CliRunner()


# --------------------------------------------------------------------------- parsing (no replays)


def test_parse_grid_types_follow_lawparams() -> None:
    specs = sweepable_params()
    assert "contact_force_fraction" in specs and "region_overrides" not in specs
    grid = parse_grid(["contact_force_fraction=0.2, 0.6", "trigger=kkt,paper"])
    assert grid == {"contact_force_fraction": [0.2, 0.6], "trigger": ["kkt", "paper"]}
    optional = [name for name, spec in specs.items() if spec.optional and spec.kind == "float"]
    assert optional, "LawParams has no `float | None` field to test"
    name = optional[0]
    assert parse_grid([f"{name}=derived,1.5"]) == {name: [None, 1.5]}
    assert parse_grid([f"{name}=None,2"]) == {name: [None, 2.0]}
    assert combinations({"a": [1, 2], "b": ["x", "y"]}) == [
        {"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 2, "b": "x"}, {"a": 2, "b": "y"},
    ]  # fmt: skip
    assert ParamSpec("n", "int").parse("3") == 3
    with pytest.raises(UsageError, match="an integer"):
        ParamSpec("n", "int").parse("1.5")


@pytest.mark.parametrize(
    ("items", "needle"),
    [
        (["no_such_param=1,2"], "no_such_param is not a LawParams field"),
        (["region_overrides=1"], "region_overrides cannot be swept"),
        (["contact_force_fraction=0.2,abc"], "contact_force_fraction: bad value 'abc'; allowed: a finite number"),
        (["contact_force_fraction="], "contact_force_fraction: empty list"),
        (["contact_force_fraction=nan"], "bad value 'nan'"),
        (["contact_force_fraction=inf"], "bad value 'inf'"),
        (["contact_force_fraction=derived"], "bad value 'derived'"),
        (["contact_force_fraction=1.5"], "contact_force_fraction: bad value '1.5'"),  # LawParams rejects it
        (["trigger=sometimes"], "trigger: bad value 'sometimes'; allowed: kkt or paper"),
        (["contact_force_fraction=0.2", "contact_force_fraction=0.3"], "given twice"),
        (["contact_force_fraction=0.2,0.2"], "given twice"),
        (["justaname"], "NAME=v1,v2"),
        ([], "at least one --param"),
    ],
)
def test_bad_grid_is_one_line_usage_error(items: list[str], needle: str) -> None:
    with pytest.raises(UsageError) as info:
        parse_grid(items)
    assert needle in str(info.value)
    assert "\n" not in str(info.value)


def test_too_many_replays_is_refused_before_loading() -> None:
    grid = {"contact_force_fraction": [round(0.01 * k, 2) for k in range(1, 35)], "trigger": ["kkt", "paper"]}
    n = 34 * 2 * 3
    assert n > MAX_RUNS
    with pytest.raises(UsageError, match=f"{n} replays"):
        run_sweep(Path("/nonexistent.bag"), AnalyzeOptions(), grid)


def test_coerce_grid_accepts_typed_values() -> None:
    assert coerce_grid({"contact_force_fraction": [1, 0.5]}) == {"contact_force_fraction": [1.0, 0.5]}


# --------------------------------------------------------------------------- helpers (no replays)


def test_staged_output_is_atomic(tmp_path: Path) -> None:
    out = tmp_path / "target"
    with pytest.raises(RuntimeError), staged_output(out, force=False) as stage:
        (stage / "half.txt").write_text("x")
        raise RuntimeError("boom")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with staged_output(out, force=False) as stage:
        (stage / "a.txt").write_text("1")
    assert (out / "a.txt").read_text() == "1"
    with pytest.raises(OutputExistsError), staged_output(out, force=False):
        pytest.fail("must not be entered")
    with staged_output(out, force=True) as stage:
        (stage / "b.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "b.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["target"]  # no staging or old folder left


def test_time_at_bound_counts_braking_steps_before_contact() -> None:
    idx = pd.Index(np.arange(10, dtype=np.int64) * 2_000_000, name="time_ns")  # 2 ms period
    frame = pd.DataFrame(
        {"d~a~hand": [0, 1, 1, 0, 0, 0, 1, 1, 1, 1.0], "d~b~hand": [0, 0, 0, 0, 2, 0, 0, 0, 0, 0.0],
         "d_bec": [1, 1, 0, 0, 0, 0, 0, 0, 0, 1.0]},
        index=idx,
    )  # fmt: skip
    # contact at 12 ms: rows 0..5 are before it; dsec brakes on rows 1, 2, 4; bec on rows 0, 1
    assert time_at_bound_s(frame, "dsec", 0.012) == pytest.approx(3 * 0.002, abs=1e-15)
    assert time_at_bound_s(frame, "bec", 0.012) == pytest.approx(2 * 0.002, abs=1e-15)
    assert time_at_bound_s(frame, "fi", 0.012) == 0.0
    assert time_at_bound_s(frame, "dsec", None) == pytest.approx(7 * 0.002, abs=1e-15)


# --------------------------------------------------------------------------- replays


@pytest.fixture(scope="module")
def dsec_sweep() -> SweepResult:
    return run_sweep(FIXTURE, AnalyzeOptions(controllers=("dsec",)), GRID)


def test_row_equals_a_direct_replay(dsec_sweep: SweepResult) -> None:
    assert [(r["contact_force_fraction"], r["controller"]) for r in dsec_sweep.rows] == [(0.2, "dsec"), (0.6, "dsec")]
    run = load_run(FIXTURE, AnalyzeOptions())
    law = LawParams().with_changes(contact_force_fraction=0.6)
    cf = replay(run.run_table, run.model, run.primitives, run.body_model, ["dsec"], law=law)[0]
    s = summarize(cf.result)
    row = dsec_sweep.rows[1]
    expected = {
        "peak_impact_force_n": s.peak_impact_force_n, "first_contact_s": s.first_contact_s,
        "impact_speed_mps": s.impact_speed_mps, "completion_time_s": s.completed_s,
        "max_energy_ratio": s.max_energy_ratio, "steps_over_bound": s.steps_over_bound,
    }  # fmt: skip
    for key, want in expected.items():
        if want is None:
            assert row[key] is None, key
        else:
            assert row[key] == pytest.approx(want, rel=0.0, abs=1e-12), key
    # time at bound, recomputed here from the frame with pandas
    frame = cf.result.frame
    damping = frame.filter(regex=r"^d~")
    before = frame.index < round(s.first_contact_s * 1e9) if s.first_contact_s is not None else slice(None)
    steps = int((damping[before] > 0).any(axis=1).sum())
    period = pd.Series(frame.index).diff().median() * 1e-9
    assert row["time_at_bound_s"] == pytest.approx(steps * period, abs=1e-12)
    assert steps > 0  # DSEC does brake on this approach
    # the contacted part and its ISO region, and the limits drawn on the figure
    first = cf.result.contacts.sort_values("start_s").iloc[0]
    assert row["contact_part"] == first["body"]
    assert row["contact_region"] == run.run_table.human_parts()[first["body"]].region
    region = run.body_model.region(row["contact_region"])
    assert dsec_sweep.limits[row["contact_region"]] == {
        "f_t_n": region.transient_force_limit_n(), "f_qs_n": region.f_qs_n,
    }  # fmt: skip


def test_more_contact_energy_gives_no_smaller_dsec_peak(dsec_sweep: SweepResult) -> None:
    low, high = dsec_sweep.rows
    assert low["peak_impact_force_n"] > 0.0
    assert high["peak_impact_force_n"] >= low["peak_impact_force_n"]


def test_fi_does_not_depend_on_a_dsec_parameter() -> None:
    result = run_sweep(FIXTURE, AnalyzeOptions(controllers=("fi",)), GRID)
    a, b = result.rows
    assert a["peak_impact_force_n"] > 0.0
    for key in ("peak_impact_force_n", "first_contact_s", "impact_speed_mps", "completion_time_s"):
        assert a[key] == b[key], key
    assert a["time_at_bound_s"] == b["time_at_bound_s"] == 0.0


# --------------------------------------------------------------------------- CLI


@pytest.fixture(scope="module")
def library_csv(dsec_sweep: SweepResult, tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """sweep.csv as the library writes it for the in-process (jobs=1) sweep."""
    from dsec_replay.sweep import write_sweep

    return (write_sweep(dsec_sweep, tmp_path_factory.mktemp("lib") / "s") / "sweep.csv").read_bytes()


CLI_ARGS = ["sweep", str(FIXTURE), "--param", "contact_force_fraction=0.2,0.6", "--controllers", "dsec"]


def test_cli_writes_the_files_and_refuses_to_overwrite(tmp_path: Path, dsec_sweep: SweepResult, library_csv: bytes) -> None:
    out = tmp_path / "sweep1"
    res = runner.invoke(app, [*CLI_ARGS, "--out", str(out)])
    assert res.exit_code == 0, res.output + res.stderr
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "sweep.csv", "sweep.json", "sweep.md", "sweep.png"]
    assert "sweep 1/2: contact_force_fraction=0.2 dsec" in res.stderr
    assert "sweep 2/2: contact_force_fraction=0.6 dsec" in res.stderr
    assert (out / "sweep.csv").read_bytes() == library_csv
    csv = pd.read_csv(out / "sweep.csv")
    assert list(csv.columns) == ["contact_force_fraction", "controller", *RESULT_COLUMNS]
    for got, want in zip(csv.to_dict(orient="records"), dsec_sweep.rows, strict=True):
        for key in ("contact_force_fraction", "peak_impact_force_n", "time_at_bound_s", "max_energy_ratio"):
            assert got[key] == pytest.approx(want[key], abs=1e-12), key
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["grid"] == GRID and doc["base_law"] == json.loads(json.dumps(LawParams().as_dict()))
    assert len(doc["input"]["sha256"]) == 64 and doc["tool"]["version"]
    assert len(doc["rows"]) == 2
    assert "| contact_force_fraction | controller |" in (out / "sweep.md").read_text()
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "peak F (N)" in res.stdout  # the terminal table

    again = runner.invoke(app, [*CLI_ARGS, "--out", str(out)])
    assert again.exit_code == 2
    assert again.stderr.strip() == f"dsec-replay: error: {out} exists; use --force to replace it"


def test_cli_jobs_2_writes_the_same_csv_bytes(tmp_path: Path, library_csv: bytes) -> None:
    out = tmp_path / "sweep2"
    res = runner.invoke(app, [*CLI_ARGS, "--out", str(out), "--jobs", "2"])
    assert res.exit_code == 0, res.output + res.stderr
    assert (out / "sweep.csv").read_bytes() == library_csv


@pytest.mark.parametrize(
    "param", ["no_such_param=1", "contact_force_fraction=abc", "contact_force_fraction=5", "e_max_j=-1"]
)
def test_cli_bad_parameter_is_one_line_exit_2(tmp_path: Path, param: str) -> None:
    res = runner.invoke(app, ["sweep", str(FIXTURE), "--param", param, "--out", str(tmp_path / "x")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dsec-replay: error: --param ")
    assert param.split("=")[0] in lines[0]
    assert "Traceback" not in res.output + res.stderr
    assert not (tmp_path / "x").exists()


def test_files_of_a_synthetic_sweep(tmp_path: Path) -> None:
    """Categorical and optional values, completion times and a held grid (no replays)."""
    grid = {"e_max_j": [None, 10.0, 20.0], "trigger": ["kkt", "paper"]}
    rows = []
    for i, combo in enumerate(combinations(grid)):
        for c in ("fi", "bec", "dsec"):
            rows.append({**combo, "combination": i, "controller": c, "peak_impact_force_n": 10.0 + i,
                         "first_contact_s": None if c == "bec" else 1.0, "impact_speed_mps": None if c == "bec" else 0.2,
                         "completion_time_s": 5.0 + i, "time_at_bound_s": 0.1 * i, "max_energy_ratio": 1.0,
                         "steps_over_bound": 0, "contact_part": None if c == "bec" else "right_hand",
                         "contact_region": None if c == "bec" else "hand"})  # fmt: skip
    result = SweepResult(FIXTURE, "0" * 64, "test", LawParams(), grid, ("fi", "bec", "dsec"), rows,
                         {"hand": {"f_t_n": 280.0, "f_qs_n": 140.0}})  # fmt: skip
    from dsec_replay.sweep import write_sweep

    out = write_sweep(result, tmp_path / "s")
    csv = pd.read_csv(out / "sweep.csv")
    assert list(csv["e_max_j"][:6]) == ["derived"] * 6 and csv["e_max_j"][6] == "10.0"
    assert csv["first_contact_s"].isna().sum() == 6
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["grid"]["e_max_j"] == [None, 10.0, 20.0] and doc["rows"][1]["first_contact_s"] is None
    assert "| derived | kkt | bec | 10.0 | n/a |" in (out / "sweep.md").read_text()
    assert (out / "sweep.png").stat().st_size > 10_000


def test_bad_controllers_and_jobs_are_refused_before_loading() -> None:
    missing = Path("/nonexistent.bag")
    with pytest.raises(UsageError, match="twice"):
        run_sweep(missing, AnalyzeOptions(controllers=("dsec", "dsec")), GRID)
    with pytest.raises(UsageError, match="empty"):
        run_sweep(missing, AnalyzeOptions(controllers=()), GRID)
    with pytest.raises(UsageError, match="--jobs must be >= 1"):
        run_sweep(missing, AnalyzeOptions(), GRID, jobs=0)
