"""The Rerun timeline of ``analyze``: written with the SDK, read back with rerun's own reader.

The analysis is the real pipeline on ``fixtures/ee_hand_dsec_t000.bag`` (recorded + fi, bec,
dsec), built once for the module. The checks compare what ``rerun.chunk.RrdReader`` reads back
with the analysis tables, with metrics.json (contacts, peak forces, ISO limits), with the body
model loaded independently, and with geometry the timeline code does not compute (the closest
points of the distance module must lie on the surface of the primitives the timeline placed).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.render.selection import SOURCES, TOP_PAIRS, energy_ratio, ranked_pairs
from dsec_replay.render.timeline import (
    AMBER_RGBA,
    GREEN_RGBA,
    POSE_RATE_HZ,
    RED_RGBA,
    SCALAR_BUCKET_S,
    minmax_indices,
    ratio_colors,
    rotation_to_quaternion_xyzw,
    size_budget_bytes,
    stride_indices,
    write_timeline,
)

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)

LABELS = {"recorded": "Recorded", "fi": "FI", "bec": "BEC", "dsec": "DSEC-Aware"}
#: The quick start's timeline must stay below this (docs/timeline.md: "a few MB at most").
QUICK_START_MAX_BYTES = 3_000_000


@pytest.fixture(scope="module")
def analysis(quickstart_analysis: Any) -> Any:
    return quickstart_analysis  # (tests/conftest.py)


@pytest.fixture(scope="module")
def rrd(analysis: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("timeline") / "timeline.rrd"
    return write_timeline(analysis, out, analysis.primitives)


def _read(path: Path) -> dict[str, dict[str, list[Any]]]:
    """entity path -> column -> values over its chunks (time in int64 ns; static: "static:...")."""
    out: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        for name in names:
            if name == "rerun.controls.RowId":
                continue
            col = batch.column(names.index(name))
            key = name if not chunk.is_static else f"static:{name}"
            values = col.cast("int64").to_pylist() if name == "time" else col.to_pylist()
            out[chunk.entity_path][key].extend(values)
    return out


@pytest.fixture(scope="module")
def content(rrd: Path) -> dict[str, dict[str, list[Any]]]:
    return _read(rrd)


def _scalars(content: dict[str, Any], entity: str) -> dict[int, float]:
    ent = content[entity]
    return dict(zip(ent["time"], (v[0] for v in ent["Scalars:scalars"]), strict=True))


def _worst(analysis: Any, source: str) -> Any:
    return ranked_pairs(analysis, source)[0]


def _rows(analysis: Any, source: str, pair: str) -> Any:
    p = analysis.pairs
    return p[(p["source"] == source) & (p["pair"] == pair)].sort_values("time_ns")


def test_paths_are_readable(content: dict[str, Any]) -> None:
    assert not [e for e in content if "\\" in e]  # no escaped part anywhere
    assert "/pairs/Recorded/ee_sphere/right_hand/distance_m" in content
    assert "/pairs/DSEC-Aware/ee_sphere/right_hand/iso_f_t_n" in content
    assert not [e for e in content if "~" in e]


def test_size_within_the_documented_budget(analysis: Any, rrd: Path) -> None:
    size = rrd.stat().st_size
    assert size < size_budget_bytes(analysis)
    assert size < QUICK_START_MAX_BYTES


def test_worst_pair_series(analysis: Any, content: dict[str, Any]) -> None:
    """distance, v_proj, F_T and the rest for the worst pair of each source; values are table
    values at the same instants, and the extremes survive the decimation exactly."""
    from dsec_replay.physics.body_model import load_body_model

    for source in SOURCES:
        worst = _worst(analysis, source)
        assert worst.pair == "ee_sphere~right_hand"  # the one pair in contact (metrics.json)
        rows = _rows(analysis, source, worst.pair)
        base = f"/pairs/{LABELS[source]}/ee_sphere/right_hand"
        for col in ("distance_m", "v_proj_mps", "energy_j", "energy_bound_j", "f_imp_n",
                    "danger_index_j", "d_dsec_nspm"):  # fmt: skip
            got = _scalars(content, f"{base}/{col}")
            table = dict(zip(rows["time_ns"].tolist(), rows[col].tolist(), strict=True))
            assert all(table[t] == v for t, v in got.items()), (source, col)
            assert min(got.values()) == rows[col].min() and max(got.values()) == rows[col].max()
            span_s = (rows["time_ns"].iloc[-1] - rows["time_ns"].iloc[0]) * 1e-9
            assert len(got) <= 2 * (span_s // SCALAR_BUCKET_S + 1) + 2  # min + max per bucket
            assert len(got) < len(rows)
        region = load_body_model("iso15066").region("hand")
        f_t = _scalars(content, f"{base}/iso_f_t_n")
        assert set(f_t.values()) == {region.transient_force_limit_n()} == {280.0}
        assert sorted(f_t) == [int(rows["time_ns"].iloc[0]), int(rows["time_ns"].iloc[-1])]
        assert set(_scalars(content, f"{base}/iso_f_qs_n").values()) == {region.f_qs_n}
        e_lim = _scalars(content, f"{base}/iso_energy_limit_j")
        assert set(e_lim.values()) == {region.energy_limit_j()}


def test_peak_force_survives_exactly(analysis: Any, content: dict[str, Any]) -> None:
    for source in SOURCES:
        (contact,) = analysis.metrics["sources"][source]["contacts"]
        peak = contact["peak_force_n"]
        force = _scalars(content, f"/robot/{LABELS[source]}/contact_force_n")
        robot = analysis.robot[analysis.robot["source"] == source]
        t_peak = int(robot.loc[robot["contact_force_n"].idxmax(), "time_ns"])
        assert force[t_peak] == peak == max(force.values())
        assert len(force) < len(robot)  # decimated, yet the peak sample is there
        marker = _scalars(
            content, f"/pairs/{LABELS[source]}/ee_sphere/right_hand/contact_peak_force_n"
        )
        assert marker == {t_peak: peak}


def test_contact_events(analysis: Any, content: dict[str, Any]) -> None:
    t0 = analysis.metrics["input"]["start_ns"]
    for source in SOURCES:
        (contact,) = analysis.metrics["sources"][source]["contacts"]
        ev = content[f"/events/{LABELS[source]}"]
        texts = [t[0] for t in ev["TextLog:text"]]
        when = {text.split(":")[0]: t for text, t in zip(texts, ev["time"], strict=True)}
        assert when["start"] == contact["start_ns"]
        assert when["impact"] == t0 + round(contact["impact_time_s"] * 1e9)
        assert when["end"] == t0 + round(contact["end_s"] * 1e9)
        robot = analysis.robot[analysis.robot["source"] == source]
        assert when["peak"] == int(robot.loc[robot["contact_force_n"].idxmax(), "time_ns"])
        assert ev["time"] == sorted(ev["time"]) and len(texts) == 4
        assert all(
            f"peak {contact['peak_force_n']:.1f} N ({contact['force_kind']})" in t for t in texts
        )
        assert all("ee_sphere/right_hand (hand)" in t and "F_T 280 N" in t for t in texts)


def test_top_pairs_only(analysis: Any, content: dict[str, Any]) -> None:
    for source in SOURCES:
        prefix = f"/pairs/{LABELS[source]}/"
        logged = {e[len(prefix) :].rsplit("/", 1)[0] for e in content if e.startswith(prefix)}
        assert logged == {p.path for p in ranked_pairs(analysis, source)[:TOP_PAIRS]}
        assert len(logged) == TOP_PAIRS < analysis.pairs["pair"].nunique()


def test_time_and_pose_rate(analysis: Any, content: dict[str, Any]) -> None:
    idx = analysis.run_table.frame.index.to_numpy()
    t = content["/world/Recorded/robot/ee_sphere"]["time"]
    assert t == idx[stride_indices(idx, POSE_RATE_HZ)].tolist()
    assert t[0] == int(idx[0]) and len(t) <= np.ceil((idx[-1] - idx[0]) * 1e-9 * POSE_RATE_HZ) + 1
    ke = content["/robot/Recorded/kinetic_energy_j"]["time"]
    assert min(ke) == int(idx[0]) and max(ke) == int(idx[-1])  # first and last samples kept


def _placement(
    content: dict[str, Any], source: str, prim: str, t_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    ent = content[f"/world/{LABELS[source]}/robot/{prim}"]
    i = ent["time"].index(t_ns)
    x, y, z, w = ent["Transform3D:quaternion"][i][0]
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    return rot, np.asarray(ent["Transform3D:translation"][i][0], dtype=float)


@pytest.mark.parametrize("source", ["recorded", "dsec"])
def test_placed_primitives_hold_the_closest_points(
    analysis: Any, content: dict[str, Any], source: str
) -> None:
    """The distance module's robot point p of a pair lies on the primitive the timeline placed."""
    from dsec_replay.model.primitives import Capsule, Sphere

    by_name = {p.name: p for p in analysis.primitives}
    all_pairs = analysis.pairs
    pairs = all_pairs[(all_pairs["source"] == source) & (all_pairs["distance_m"] > 1e-3)]
    checked = 0
    for name in ("ee_sphere", "forearm", "upper_arm"):
        prim = by_name[name]
        kept = set(content[f"/world/{LABELS[source]}/robot/{name}"]["time"])
        rows = pairs[(pairs["primitive"] == name) & pairs["time_ns"].isin(kept)]
        for _, row in rows.iloc[:: max(1, len(rows) // 5)].iterrows():
            rot, t = _placement(content, source, name, int(row["time_ns"]))
            p = row[["px", "py", "pz"]].to_numpy(dtype=float)
            if isinstance(prim.shape, Sphere):
                gap = np.linalg.norm(p - t)
            else:
                assert isinstance(prim.shape, Capsule)
                shape = content[f"/world/{LABELS[source]}/robot/{name}"]
                (offset,) = shape["static:Capsules3D:translations"][0]
                (length,) = shape["static:Capsules3D:lengths"][0]
                a = t + rot @ np.asarray(offset)
                b = t + rot @ (np.asarray(offset) + np.array([0.0, 0.0, length]))
                s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
                gap = np.linalg.norm(p - (a + s * (b - a)))
            assert gap == pytest.approx(prim.shape.radius_m, abs=2e-5), (name, row["time_ns"])
            checked += 1
    assert checked >= 10


def test_arrow_is_the_most_critical_pair(analysis: Any, content: dict[str, Any]) -> None:
    ent = content["/world/Recorded/critical_arrow"]
    rec = analysis.pairs[analysis.pairs["source"] == "recorded"]
    rec = rec[rec["time_ns"].isin(set(ent["time"]))]
    assert (rec["energy_bound_j"] > 0).all()
    ratio = (rec["energy_j"] / rec["energy_bound_j"]).to_numpy()
    worst = rec.iloc[int(np.argmax(ratio))]
    i = ent["time"].index(int(worst["time_ns"]))
    assert ent["Arrows3D:labels"][i] == [f"{worst['primitive']}/{worst['body_part']}"]
    r_max = float(ratio.max())
    expected = RED_RGBA if r_max >= 1 else AMBER_RGBA if r_max >= 0.8 else GREEN_RGBA
    assert ent["Arrows3D:colors"][i] == [expected]
    np.testing.assert_allclose(
        ent["Arrows3D:origins"][i][0], worst[["px", "py", "pz"]].to_numpy(float), atol=1e-6
    )
    vec = np.asarray(ent["Arrows3D:vectors"][i][0])
    np.testing.assert_allclose(
        vec / np.linalg.norm(vec), worst[["rx", "ry", "rz"]].to_numpy(float), atol=1e-6
    )
    assert np.linalg.norm(vec) == pytest.approx(max(float(worst["distance_m"]), 0.05), rel=1e-6)


def test_blueprint_is_saved(rrd: Path) -> None:
    reader = RrdReader(rrd)
    assert [s.application_id for s in reader.recordings()] == ["dsec_replay"]
    bps = reader.blueprints()
    assert len(bps) == 1 and bps[0].application_id == "dsec_replay"
    paths = {c.entity_path for c in reader.stream(store=bps[0]).to_chunks()}
    assert "/viewport" in paths
    views = sum(p.startswith("/view/") and p.count("/") == 2 for p in paths)
    assert views == 4 + 6 + 1  # a 3-D view per source, 6 time-series views, the event log


def test_replaced_atomically(analysis: Any, tmp_path: Path) -> None:
    out = tmp_path / "t.rrd"
    out.write_bytes(b"old")
    write_timeline(analysis, out, analysis.primitives)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.rrd"]  # no temporary file left
    assert out.read_bytes()[:3] != b"old"


def test_minmax_decimation_closed_form() -> None:
    t = np.arange(0, 100_000_000, 1_000_000, dtype=np.int64)  # 100 samples at 1 kHz
    v = np.zeros(100)
    v[37], v[38], v[71] = 5.0, -2.0, 9.0
    keep = minmax_indices(t, v, 20_000_000)  # 20 ms buckets of 20 samples
    assert {0, 99, 37, 38, 71} <= set(keep.tolist())
    # per bucket: the first minimum and the first maximum (ties: the earliest index)
    assert keep.tolist() == [0, 37, 38, 40, 60, 71, 80, 99]
    assert minmax_indices(t[:2], v[:2], 20_000_000).tolist() == [0, 1]
    assert stride_indices(t, 50.0).tolist() == list(range(0, 100, 20))


def _minmax_by_sorting(t: np.ndarray, v: np.ndarray, bucket_ns: int) -> np.ndarray:
    """The decimation's definition by two stable sorts (NaN last): the first minimum and the first
    maximum of each bucket, the first and last samples (the former implementation)."""
    bucket = (t - t[0]) // bucket_ns
    starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
    by_min, by_max = np.lexsort((v, bucket)), np.lexsort((-v, bucket))
    return np.unique(np.concatenate([by_min[starts], by_max[starts], [0, len(t) - 1]]))


def test_minmax_decimation_equals_the_sorting_definition() -> None:
    """Random series with ties, NaN (some buckets all NaN, one series all NaN) and infinities:
    the O(n) decimation keeps exactly the samples of the sorting definition."""
    rng = np.random.default_rng(7)
    for trial in range(300):
        n = int(rng.integers(3, 2000))
        t = np.cumsum(rng.integers(1, 5_000_000, n)).astype(np.int64)
        v = rng.normal(size=n)
        if trial % 3 == 0:
            v = np.round(v, 1)  # ties: the earliest index wins
        if trial % 5 == 0:
            v[rng.random(n) < 0.3] = np.nan
        if trial % 7 == 0:
            v[:50] = np.nan  # whole buckets of NaN: their first sample
        if trial % 11 == 0:
            v[:] = np.nan
        if trial % 13 == 0:
            v[rng.random(n) < 0.1] = np.inf
            v[rng.random(n) < 0.1] = -np.inf
        bucket_ns = int(rng.integers(1, 50_000_000))
        assert minmax_indices(t, v, bucket_ns).tolist() == _minmax_by_sorting(t, v, bucket_ns).tolist(), trial


def test_ratio_and_colours_closed_form() -> None:
    r = energy_ratio(np.array([1.0, 0.0, 2.0, 0.79]), np.array([2.0, 0.0, 0.0, 1.0]))
    assert r.tolist() == [0.5, 0.0, np.inf, 0.79]
    assert ratio_colors(np.array([0.79, 0.8, 0.99, 1.0, np.inf])).tolist() == [
        GREEN_RGBA, AMBER_RGBA, AMBER_RGBA, RED_RGBA, RED_RGBA]  # fmt: skip


def test_quaternion_closed_form() -> None:
    th = 0.7
    rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    rx_pi = np.diag([1.0, -1.0, -1.0])  # w = 0: the trace branch would divide by zero
    ry_pi = np.diag([-1.0, 1.0, -1.0])
    q = rotation_to_quaternion_xyzw(np.stack([rz, rx_pi, ry_pi, np.eye(3)]))
    np.testing.assert_allclose(q[0], [0, 0, np.sin(th / 2), np.cos(th / 2)], atol=1e-12)
    np.testing.assert_allclose(np.abs(q[1]), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.abs(q[2]), [0, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(q[3], [0, 0, 0, 1], atol=1e-12)


def test_no_import_circle() -> None:
    """render does not import the analysis at module level, nor the analysis render (or rerun)."""
    import subprocess
    import sys

    code = (
        "import sys, dsec_replay.render.timeline, dsec_replay.render.export\n"
        "assert 'dsec_replay.analysis' not in sys.modules\n"
        "del sys.modules['dsec_replay.render.timeline'], sys.modules['dsec_replay.render.export']\n"
        "import dsec_replay.analysis\n"
        "assert 'dsec_replay.render.timeline' not in sys.modules and 'rerun' not in sys.modules\n"
    )
    subprocess.run(
        [sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1]
    )


def test_ranked_pairs_the_same_from_blocks_and_any_row_order(analysis: Any) -> None:
    """The pair-block path (per pair its first row and maximum by segment) ranks as the scatter
    path a table in any row order takes."""
    for source in SOURCES:
        pairs = analysis.source_pairs(source)
        shuffled = pairs.sample(frac=1.0, random_state=1)
        assert ranked_pairs(analysis, source, pairs) == ranked_pairs(analysis, source, shuffled), source
