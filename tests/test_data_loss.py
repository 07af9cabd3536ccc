"""Lost data is never silent and clocks are checked (issue 12 findings 1 and 2, reproduced first).

A chunk lost in the middle of an MCAP file used to turn a FAIL audit into PASS; one flipped bit
in a stamp used to stretch a 1.3 s run to 12 days (and hang the replay). Both are now carried in
the run table's health, warned about, written in metrics.json/audit.json, make the audit
INCONCLUSIVE (never PASS), and are an error (exit 3) with ``--strict``.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from dsec_replay.io.timebase import clock_outliers
from dsec_replay_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
MCAP = ROOT / "fixtures" / "platform_foot_bec_t000.mcap"
BAG = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
runner = CliRunner()


def _corrupt_chunk(src: Path, dst: Path) -> tuple[int, int]:
    """Overwrite 4 bytes inside the chunk holding the contact (CRC mismatch); its log-time span."""
    data = bytearray(src.read_bytes())
    with src.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
    assert len(chunks) >= 2
    chunk = chunks[-1]  # the last chunk: 1.28 s on, where the foot is hit (1.57 s)
    pos = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[pos:pos + 4] = b"\xf0\xff\xff\xff"
    dst.write_bytes(bytes(data))
    return chunk.message_start_time, chunk.message_end_time


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, tuple[int, int]]:
    if not MCAP.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    dst = tmp_path_factory.mktemp("loss") / "platform_foot_damaged.mcap"
    return dst, _corrupt_chunk(MCAP, dst)


def _audit(path: Path, out: Path, *extra: str) -> tuple[int, str, dict]:
    res = runner.invoke(app, ["audit", str(path), "--out", str(out), "--no-counterfactual", *extra])
    doc = json.loads((out / "audit.json").read_text()) if (out / "audit.json").exists() else {}
    return res.exit_code, res.output, doc


def test_a_lost_chunk_never_passes(damaged: tuple[Path, tuple[int, int]], tmp_path: Path) -> None:
    path, (lo, hi) = damaged
    code, _, intact = _audit(MCAP, tmp_path / "intact", "--fail-on-violation")
    assert intact["overall"]["verdict"] == "FAIL" and code == 4  # the foot is hit in the intact run
    code, out, doc = _audit(path, tmp_path / "damaged", "--fail-on-violation")
    assert doc["overall"]["verdict"] == "INCONCLUSIVE", doc["overall"]
    assert code == 0 and "Traceback" not in out
    assert doc["input"]["data_loss"] is True and doc["input"]["skipped_chunks"] >= 1
    lost = doc["input"]["lost"][0]
    assert lost["end_s"] - lost["start_s"] == pytest.approx((hi - lo) * 1e-9, abs=1e-6)
    assert "CRC" in lost["what"] and any("cannot PASS" in n for n in doc["overall"]["notes"])


def test_lost_data_warned_and_in_metrics(damaged: tuple[Path, tuple[int, int]], tmp_path: Path) -> None:
    path, _ = damaged
    res = runner.invoke(app, ["analyze", str(path), "--out", str(tmp_path / "a"), "--no-counterfactual", "--no-rerun"])
    assert res.exit_code == 0, res.output
    assert "warning: recording: " in res.output and "skipped: chunk CRC mismatch" in res.output
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert any("skipped" in w for w in m["warnings"])
    assert m["verdict"]["verdict"] != "PASS"


def test_strict_refuses_lost_data(damaged: tuple[Path, tuple[int, int]], tmp_path: Path) -> None:
    path, _ = damaged
    code, out, _ = _audit(path, tmp_path / "s", "--strict")
    assert code == 3 and "--strict: the recording lost data" in out
    code, _, doc = _audit(MCAP, tmp_path / "ok", "--strict")
    assert code == 0 and doc["input"]["data_loss"] is False


def test_clock_outliers_closed_cases() -> None:
    log = (np.arange(200) * 10_000_000).astype(np.int64)  # 100 Hz
    hdr = log - 2_000_000  # 2 ms latency
    hdr[57] += 2**20 * 1_000_000_000  # one flipped bit of the seconds: +12 days
    bad, note = clock_outliers("/js", log, hdr, "header")
    assert np.flatnonzero(bad).tolist() == [57] and note is not None and "1 of 200" in note
    # a real pause of 0.3 s in a 30 Hz stream moves every later sample: a gap, not a clock error
    t = np.concatenate([np.arange(30), np.arange(39, 69)]).astype(np.int64) * 33_333_333
    bad, note = clock_outliers("/human", t, t, "log")
    assert not bad.any() and note is None
    # an isolated log-time jump that comes back (corrupted record), found without header stamps
    lt = log.copy()
    lt[120] += 50 * 1_000_000_000
    bad, _ = clock_outliers("/cmd", lt, lt, "log")
    assert np.flatnonzero(bad).tolist() == [120]


def test_flipped_stamp_bit_is_dropped_not_a_12_day_run(tmp_path: Path) -> None:
    if not BAG.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    data = bytearray(BAG.read_bytes())
    pos = data.find(struct.pack("<I", 1_700_000_001), len(data) // 2)  # a stamp's seconds (t0 = 1.7e9 s)
    assert pos > 0
    data[pos + 2] ^= 0x10  # +2^20 s
    bad = tmp_path / "flipped.bag"
    bad.write_bytes(bytes(data))
    res = runner.invoke(app, ["analyze", str(bad), "--out", str(tmp_path / "a"), "--no-counterfactual", "--no-rerun"])
    assert res.exit_code == 0, res.output
    assert "clock: " in res.output and "dropped" in res.output
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["input"]["duration_s"] == pytest.approx(1.332, abs=0.01)
    res = runner.invoke(app, ["analyze", str(bad), "--out", str(tmp_path / "b"), "--no-counterfactual", "--strict"])
    assert res.exit_code == 3 and "clock: " in res.output


def test_run_table_longer_than_the_index_is_a_clock_problem() -> None:
    from types import SimpleNamespace

    from dsec_replay.io.runtable_build import _index_span_problem

    rec = SimpleNamespace(start_ns=0, end_ns=10 * 10**9)  # the index: 10 s of messages
    ok = np.array([0, 10_500_000_000], dtype=np.int64)  # within max(1 s, 10 %)
    assert _index_span_problem(rec, ok) is None  # type: ignore[arg-type]
    bad = np.array([0, 12 * 10**9], dtype=np.int64)
    note = _index_span_problem(rec, bad)  # type: ignore[arg-type]
    assert note is not None and note.startswith("clock: the run table spans 12.000 s") and "10.000 s" in note
