"""The run folder (dsec_replay/run_folder.py): the pairs table written per source, the timeline
in a forked child, against the old paths (one concatenated table; the timeline written here)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from dsec_replay.render.selection import pairs_by_source
from dsec_replay.run_folder import write_parquet, write_run
from tests.rrd_content import rrd_content

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"


@pytest.fixture(scope="module")
def analysis() -> Any:
    if not FIXTURE.exists():
        pytest.skip(f"fixture {FIXTURE.name} missing")
    from dsec_replay.analysis import AnalyzeOptions, analyze_recording

    return analyze_recording(FIXTURE, AnalyzeOptions(sensitivity=False))


@pytest.fixture(scope="module")
def folders(analysis: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("run_folder")
    out = {"forked": root / "forked", "serial": root / "serial"}
    write_run(analysis, out["forked"], command="t", fork=True)
    write_run(analysis, out["serial"], command="t", fork=False)
    return out


def _concatenated_file(frames: list[pd.DataFrame], path: Path) -> Path:
    """What run_folder wrote before: one concatenated table through pandas."""
    pd.concat(frames, ignore_index=True).to_parquet(path, index=False)
    return path


def test_per_source_parquet_reads_back_as_the_concatenated_table(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    frames = [
        pd.DataFrame({
            "time_ns": np.arange(n, dtype=np.int64) * 2_000_000,
            "source": pd.array([src] * n, dtype="str"),
            "pair": pd.array([f"link~part{i % 3}" for i in range(n)], dtype="str"),
            "distance_m": rng.normal(size=n),
            "closable": rng.random(n) > 0.5,
        })
        for src, n in (("recorded", 700), ("fi", 0), ("dsec", 1300))
    ]  # fmt: skip
    write_parquet(frames, tmp_path / "new.parquet")
    old = _concatenated_file(frames, tmp_path / "old.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "new.parquet"), pd.read_parquet(old))
    assert pq.read_schema(tmp_path / "new.parquet").equals(pq.read_schema(old), check_metadata=True)
    assert pq.ParquetFile(tmp_path / "new.parquet").num_row_groups == 3  # one per source (the empty one too)
    # min/max statistics for the row-selecting columns (time, names), which a filtered read uses
    meta = pq.ParquetFile(tmp_path / "new.parquet").metadata.row_group(2)
    stats = {meta.column(i).path_in_schema: meta.column(i).statistics for i in range(meta.num_columns)}
    assert (stats["time_ns"].min, stats["time_ns"].max) == (0, 1299 * 2_000_000)
    assert stats["pair"].has_min_max and stats["source"].has_min_max
    assert stats["distance_m"] is None or not stats["distance_m"].has_min_max
    kept = pd.read_parquet(tmp_path / "new.parquet", filters=[("time_ns", ">=", 1200 * 2_000_000)])
    assert len(kept) == 100 and set(kept["source"]) == {"dsec"}


def test_analysis_keeps_one_table_per_source(analysis: Any) -> None:
    tables = analysis.pair_tables
    assert list(tables) == ["recorded", "fi", "bec", "dsec"]
    for source, table in tables.items():
        assert set(table["source"].unique()) == {source}
    # the concatenation (for callers that want one table) split by source gives them back
    split = {str(s): g.reset_index(drop=True) for s, g in analysis.pairs.groupby("source", sort=False)}
    assert list(split) == list(tables)
    for source, table in pairs_by_source(analysis).items():
        pd.testing.assert_frame_equal(split[source], table.reset_index(drop=True))
    assert analysis.source_pairs("none").columns.tolist() == analysis.pairs.columns.tolist()
    assert len(analysis.source_pairs("none")) == 0


def test_pairs_file_equals_the_concatenated_table(analysis: Any, folders: dict[str, Path], tmp_path: Path) -> None:
    old = _concatenated_file(list(analysis.pair_tables.values()), tmp_path / "old.parquet")
    for folder in folders.values():
        new = folder / "pairs.parquet"
        pd.testing.assert_frame_equal(pd.read_parquet(new), pd.read_parquet(old))
        assert pq.read_schema(new).equals(pq.read_schema(old), check_metadata=True)
        robot = pd.read_parquet(folder / "robot.parquet")
        pd.testing.assert_frame_equal(robot, analysis.robot.reset_index(drop=True))


def test_forked_and_serial_folders_are_the_same(folders: dict[str, Path]) -> None:
    forked, serial = folders["forked"], folders["serial"]
    names = sorted(str(p.relative_to(forked)) for p in forked.rglob("*") if p.is_file())
    assert names == sorted(str(p.relative_to(serial)) for p in serial.rglob("*") if p.is_file())
    assert "timeline.rrd" in names
    for name in ("metrics.json", "audit.json", "audit.md", "report.md", "report.html"):
        assert (forked / name).read_bytes() == (serial / name).read_bytes(), name
    assert json.loads((forked / "metrics.json").read_text())["verdict"]
    assert (forked / "timeline.rrd").stat().st_mode & 0o777 == 0o644
    pytest.importorskip("rerun")
    a, b = rrd_content(forked / "timeline.rrd"), rrd_content(serial / "timeline.rrd")
    assert len(a) > 10 and a == b


def test_a_failed_child_leaves_the_timeline_to_the_parent(analysis: Any, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """The child's error (here: the first call raises, in the child) is not the run's: the
    parent writes the file itself, the same file."""
    import os

    import dsec_replay.run_folder as rf

    parent = os.getpid()
    real = rf._timeline

    def flaky(an: Any, path: Path, *rest: Any) -> Path:
        if os.getpid() != parent:
            raise RuntimeError("child failure")
        return real(an, path, *rest)

    monkeypatch.setattr(rf, "_timeline", flaky)
    write_run(analysis, tmp_path / "out", command="t", fork=True)
    assert (tmp_path / "out" / "timeline.rrd").is_file()
    assert not list((tmp_path / "out").glob(".timeline.rrd.*"))  # no temporary file left


@pytest.mark.parametrize(("cpus", "forked"), [(1, False), (2, True), (4, True)])
def test_the_default_forks_from_two_cpus(analysis: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           cpus: int, forked: bool) -> None:  # fmt: skip
    import dsec_replay.run_folder as rf
    from dsec_replay.progress import StepClock

    monkeypatch.setattr(rf, "usable_cpus", lambda: cpus)
    lines: list[str] = []
    write_run(analysis, tmp_path / "out", command="t", clock=StepClock(lines.append))
    (timeline,) = [line for line in lines if line.startswith("timeline")]
    assert ("forked child" in timeline) is forked
    assert (tmp_path / "out" / "timeline.rrd").is_file()
