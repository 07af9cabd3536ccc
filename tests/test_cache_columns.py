"""The cache of extracted columns (dsec_replay/batch/columns.py): exact round trip against a
fresh read on every fixture format, hit, a miss on each key component, damaged entries never
trusted, concurrent writers, an unwritable folder."""

from __future__ import annotations

import json
import multiprocessing
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas.testing as pdt
import pytest

import dsec_replay.loading
from dsec_replay.batch import cache as cache_mod
from dsec_replay.batch import columns
from dsec_replay.batch.cache import input_sha256, reading_config
from dsec_replay.batch.columns import ColumnCache, columns_key
from dsec_replay.batch.runner import analyze_one
from dsec_replay.io.runtable import RunTable
from dsec_replay.loading import read_run_table
from dsec_replay.options import AnalyzeOptions

ROOT = Path(__file__).resolve().parents[1]
#: one fixture per format: ROS 1 bag, MCAP, rosbag2 folder
FORMATS = ("ee_hand_bec_t000.bag", "platform_foot_bec_t000.mcap", "elbow_body_dsec_t000_ros2")
QUICK = AnalyzeOptions(counterfactual=False, sensitivity=False, rerun=False)


def _fixture(name: str) -> Path:
    path = ROOT / "fixtures" / name
    if not path.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    return path


def _same_table(a: RunTable, b: RunTable) -> None:
    pdt.assert_frame_equal(a.frame, b.frame, check_exact=True)
    assert list(a.frame.dtypes) == list(b.frame.dtypes)
    assert json.loads(json.dumps(a.header)) == b.header
    assert a.urdf_text == b.urdf_text


@pytest.mark.parametrize("name", FORMATS)
def test_round_trip_equals_a_fresh_read_and_metrics_are_byte_identical(name: str, tmp_path: Path) -> None:
    path = _fixture(name)
    _, fresh = read_run_table([path], QUICK)
    cache = ColumnCache(tmp_path / "columns")
    _, stored = cache.read([path], QUICK)
    assert cache.last == "stored"
    recording, cached = cache.read([path], QUICK)
    assert cache.last == "hit"
    _same_table(fresh, cached)
    _same_table(fresh, stored)
    assert recording.format == fresh.header["source"]["format"]
    assert recording.health.recovered == fresh.header["recovered"]
    plain, _, how, _ = analyze_one(str(path), QUICK)
    via_cache, _, how_cached, _ = analyze_one(str(path), QUICK, str(tmp_path / "columns"))
    assert how == "" and how_cached == "hit"
    assert json.dumps(plain, sort_keys=True) == json.dumps(via_cache, sort_keys=True)


def test_hit_does_not_read_the_recording(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _fixture(FORMATS[1])
    cache = ColumnCache(tmp_path, input_sha256(path))
    cache.read([path], QUICK)
    calls: list[Any] = []
    real = dsec_replay.loading.read_run_table

    def counting(paths: list[Path], options: AnalyzeOptions) -> Any:
        calls.append(paths)
        return real(paths, options)

    monkeypatch.setattr(dsec_replay.loading, "read_run_table", counting)
    # another law, other controllers, other humans: the same reading options, a hit
    other = replace(QUICK, controllers=("dsec",), humans={"hand": (1.0, 0.0, 1.0)}, sensitivity=True)
    cache.read([path], other)
    assert cache.last == "hit" and calls == []
    cache.read([path], replace(QUICK, time_base="log"))
    assert cache.last == "stored" and len(calls) == 1
    assert len(list(tmp_path.glob("*.parquet"))) == 2  # one entry per reading key


def test_every_key_component_changes_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    profile = tmp_path / "profile.toml"
    shutil.copy(ROOT / "dsec_replay" / "io" / "data" / "ridgeback-6dof.toml", profile)
    urdf = tmp_path / "robot.urdf"
    urdf.write_text("<robot name='a'/>")
    msgs = tmp_path / "msgs"
    (msgs / "pkg" / "msg").mkdir(parents=True)
    (msgs / "pkg" / "msg" / "A.msg").write_text("float64 x\n")
    base = AnalyzeOptions(profile=str(profile), urdf=urdf, msg_paths=(msgs,))
    sha = "a" * 64

    def key(options: AnalyzeOptions = base, digest: str = sha) -> str:
        return columns_key(digest, reading_config(options))

    keys = {"base": key()}
    keys["input"] = key(digest="b" * 64)
    keys["maps"] = key(replace(base, maps=("joint_states=/js",)))
    keys["time base"] = key(replace(base, time_base="log"))
    keys["packaged profile"] = key(replace(base, profile="ridgeback-6dof"))
    profile.write_text(profile.read_text() + "\n# edited\n")
    keys["profile content"] = key()
    urdf.write_text("<robot name='b'/>")
    keys["urdf content"] = key()
    (msgs / "pkg" / "msg" / "A.msg").write_text("float32 x\n")
    keys["msg content"] = key()
    (msgs / "pkg" / "msg" / "B.msg").write_text("float64 y\n")
    keys["msg added"] = key()
    last = key()
    monkeypatch.setattr(columns, "__version__", "9.9.9")
    keys["tool version"] = key()
    monkeypatch.setattr(columns, "__version__", dsec_replay.__version__)
    assert key() == last  # nothing else moved
    monkeypatch.setitem(cache_mod._code_digests, columns.READ_CODE, "0" * 64)
    keys["reading code"] = key()
    monkeypatch.undo()
    monkeypatch.setattr("dsec_replay.io.runtable.SCHEMA_VERSION", 99)
    keys["run table schema"] = key()
    monkeypatch.undo()
    monkeypatch.setattr(columns, "library_versions", lambda: {"numpy": "0.0"})
    keys["libraries"] = key()
    assert len(set(keys.values())) == len(keys), keys
    # what does not change a run table does not change the key
    monkeypatch.undo()
    same = replace(base, law=replace(base.law, e_max_j=1.0), controllers=("fi",), counterfactual=False,
                   humans={"hand": (0.0, 0.0, 1.0)}, strict=True)  # fmt: skip
    assert key(same) == key()


def test_reading_code_digest_covers_io_only() -> None:
    digest = cache_mod.code_sha256(columns.READ_CODE)
    assert digest != cache_mod.code_sha256() and len(digest) == 64
    assert columns.READ_CODE[0] == "io/" and not any(p.startswith(("sim/", "metrics/")) for p in columns.READ_CODE)


def _damage(kind: str, table_file: Path, key_file: Path) -> None:
    raw = table_file.read_bytes()
    if kind == "truncated":
        table_file.write_bytes(raw[: len(raw) // 2])
    elif kind == "flipped byte":
        mid = len(raw) // 2
        table_file.write_bytes(raw[:mid] + bytes([raw[mid] ^ 0xFF]) + raw[mid + 1 :])
    elif kind == "table missing":
        table_file.unlink()
    elif kind == "key file garbage":
        key_file.write_text("{not json")
    elif kind == "key file edited":
        doc = json.loads(key_file.read_text())
        doc["key"] = "0" * 64
        key_file.write_text(json.dumps(doc))
    elif kind == "digest matches a damaged table":  # someone "fixed" the digest: the bytes must still parse
        import hashlib

        table_file.write_bytes(b"PAR1 not a parquet file PAR1")
        doc = json.loads(key_file.read_text())
        doc["parquet_sha256"] = hashlib.sha256(table_file.read_bytes()).hexdigest()
        key_file.write_text(json.dumps(doc))


@pytest.mark.parametrize("kind", ["truncated", "flipped byte", "table missing", "key file garbage",
                                  "key file edited", "digest matches a damaged table"])  # fmt: skip
def test_a_damaged_entry_is_recomputed_never_trusted(kind: str, tmp_path: Path) -> None:
    path = _fixture(FORMATS[0])
    cache = ColumnCache(tmp_path)
    _, fresh = cache.read([path], QUICK)
    [table_file] = tmp_path.glob("*.parquet")
    [key_file] = tmp_path.glob("*.json")
    _damage(kind, table_file, key_file)
    key = columns_key(input_sha256(path), reading_config(QUICK))
    assert cache.load(key) is None
    _, again = cache.read([path], QUICK)
    assert cache.last == "stored"
    _same_table(fresh, again)
    cache.read([path], QUICK)
    assert cache.last == "hit"


def _writer(args: tuple[str, str, int]) -> int:
    """One concurrent writer/reader: store the entry, then load it; 1 when a load was wrong."""
    folder, path, rounds = args
    _, rt = read_run_table([Path(path)], QUICK)
    cache = ColumnCache(Path(folder))
    key = columns_key(input_sha256(Path(path)), reading_config(QUICK))
    bad = 0
    for _ in range(rounds):
        cache.store(key, rt, reading_config(QUICK))
        got = cache.load(key)
        if got is not None:
            try:
                _same_table(rt, got)
            except AssertionError:
                bad += 1
    return bad


def test_concurrent_writers_never_leave_a_partial_entry(tmp_path: Path) -> None:
    path = _fixture(FORMATS[1])
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(4) as pool:
        bad = pool.map(_writer, [(str(tmp_path), str(path), 8)] * 4)
    assert bad == [0, 0, 0, 0]
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".json", ".parquet"]  # no temporary file left
    cache = ColumnCache(tmp_path)
    _, fresh = read_run_table([path], QUICK)
    _, got = cache.read([path], QUICK)
    assert cache.last == "hit"
    _same_table(fresh, got)


def test_an_unwritable_cache_only_costs_the_read(tmp_path: Path) -> None:
    path = _fixture(FORMATS[1])
    blocker = tmp_path / "file"
    blocker.write_text("")
    cache = ColumnCache(blocker / "columns")  # a folder inside a file: cannot be created
    _, rt = cache.read([path], QUICK)
    assert cache.last == "unwritable" and len(rt.frame) > 0
