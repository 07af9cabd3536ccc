"""The Rerun timeline of ``analyze``: written with the SDK, read back with rerun's own reader.

The analysis is the real pipeline on ``fixtures/ee_hand_dsec_t000.bag`` (recorded + fi, bec,
dsec). The checks compare what ``rerun.chunk.RrdReader`` reads back with the analysis tables and
with geometry the timeline code does not compute (the closest points of the distance module must
lie on the surface of the primitives the timeline placed).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.render.timeline import (
    AMBER_RGBA,
    BEC_DAMPING_COLUMNS,
    GREEN_RGBA,
    RED_RGBA,
    SOURCES,
    TOP_PAIRS,
    energy_ratio,
    ratio_colors,
    rotation_to_quaternion_xyzw,
    write_timeline,
)

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"
#: A size budget the full-rate file of the fixture fits in (the counterfactual sources on the
#: simulator's 1 kHz grid make it larger than the default 20 MB budget).
FULL_BUDGET_BYTES = 200_000_000


@pytest.fixture(scope="module")
def analysis() -> Any:
    if not FIXTURE.exists():
        pytest.skip(f"fixture {FIXTURE.name} missing")
    from dsec_replay.analysis import AnalyzeOptions, analyze_recording

    return analyze_recording(FIXTURE, AnalyzeOptions())


@pytest.fixture(scope="module")
def primitives(analysis: Any) -> list[Any]:
    from dsec_replay.model.collision import resolve_primitives

    prims, _ = resolve_primitives(analysis.model.link_names, analysis.model.urdf_text, None)
    return prims


@pytest.fixture(scope="module")
def rrd(analysis: Any, primitives: list[Any], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("timeline") / "timeline.rrd"
    return write_timeline(analysis, out, primitives, max_bytes=FULL_BUDGET_BYTES)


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


def _esc(part: str) -> str:
    return str(rr.escape_entity_path_part(part))


def _logged_pairs(content: dict[str, Any], source: str) -> set[str]:
    """Escaped pair names with an ``energy_j`` series under ``/plots/<source>/``."""
    prefix = f"/plots/{source}/"
    return {e.split("/")[3] for e in content if e.startswith(prefix) and e.endswith("/energy_j")}


def test_entities_of_every_source(
    analysis: Any, primitives: list[Any], content: dict[str, Any]
) -> None:
    sources = [s for s in SOURCES if (analysis.robot["source"] == s).any()]
    assert sources == ["recorded", "fi", "bec", "dsec"]
    for s in sources:
        for prim in primitives:
            ent = content[f"/world/{s}/robot/{_esc(prim.name)}"]
            assert "Transform3D:translation" in ent and "Transform3D:quaternion" in ent
            assert any(k.startswith("static:") for k in ent), prim.name  # the shape
        assert "Points3D:positions" in content[f"/world/{s}/human_points"]
        assert "Arrows3D:vectors" in content[f"/world/{s}/critical_arrow"]
        robot = analysis.robot[analysis.robot["source"] == s]
        d_bec = next(c for c in BEC_DAMPING_COLUMNS if c in robot and robot[c].notna().any())
        for g in ("kinetic_energy_j", d_bec, "contact_force_n", "energy_ratio_max"):
            assert "Scalars:scalars" in content[f"/plots/{s}/{g}"], (s, g)
        n_pairs = analysis.pairs.loc[analysis.pairs["source"] == s, "pair"].nunique()
        assert n_pairs == 30
        logged = _logged_pairs(content, s)
        assert len(logged) == n_pairs  # the full-rate file fits FULL_BUDGET_BYTES: every pair
        some = min(logged)
        for q in ("energy_bound_j", "d_dsec_nspm", "p_ext_w", "p_damp_w", "f_imp_n", "danger_index_j"):
            assert "Scalars:scalars" in content[f"/plots/{s}/{some}/{q}"], (s, q)


def test_time_covers_the_recording(analysis: Any, content: dict[str, Any]) -> None:
    idx = analysis.run_table.frame.index.to_numpy()
    t = content["/world/recorded/robot/ee_sphere"]["time"]
    assert min(t) == int(idx[0]) and max(t) == int(idx[-1])
    assert len(t) == len(idx)
    every = [v for ent in content.values() for v in ent.get("time", [])]
    bec_end = int(analysis.robot.loc[analysis.robot["source"] == "bec", "time_ns"].max())
    assert min(every) == int(idx[0]) and max(every) == max(int(idx[-1]), bec_end)


def test_scalars_match_pairs_table(analysis: Any, content: dict[str, Any]) -> None:
    rec = analysis.pairs[analysis.pairs["source"] == "recorded"]
    pair = str(rec.loc[rec["energy_j"].idxmax(), "pair"])
    ent = content[f"/plots/recorded/{_esc(pair)}/energy_j"]
    rows = rec[rec["pair"] == pair].sort_values("time_ns")
    assert len(ent["time"]) == len(rows) == len(analysis.run_table.frame)
    got = dict(zip(ent["time"], (v[0] for v in ent["Scalars:scalars"]), strict=True))
    t_peak = int(rec.loc[rec["energy_j"].idxmax(), "time_ns"])
    assert got[t_peak] == pytest.approx(float(rec["energy_j"].max()), rel=0, abs=0)
    assert got[t_peak] > 0.0
    di = content[f"/plots/recorded/{_esc(pair)}/danger_index_j"]
    k = len(rows) // 2
    di_by_t = dict(zip(di["time"], (v[0] for v in di["Scalars:scalars"]), strict=True))
    assert di_by_t[int(rows["time_ns"].iloc[k])] == float(rows["danger_index_j"].iloc[k])
    ke = content["/plots/recorded/kinetic_energy_j"]
    robot = analysis.robot[analysis.robot["source"] == "recorded"].sort_values("time_ns")
    assert [v[0] for v in ke["Scalars:scalars"]] == robot["kinetic_energy_j"].tolist()


def _placement(
    content: dict[str, Any], source: str, prim: str, t_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    ent = content[f"/world/{source}/robot/{_esc(prim)}"]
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
    analysis: Any, primitives: list[Any], content: dict[str, Any], source: str
) -> None:
    """The distance module's robot point p of a pair lies on the primitive the timeline placed."""
    from dsec_replay.model.primitives import Capsule, Sphere

    by_name = {p.name: p for p in primitives}
    all_pairs = analysis.pairs
    pairs = all_pairs[(all_pairs["source"] == source) & (all_pairs["distance_m"] > 1e-3)]
    checked = 0
    for name in ("ee_sphere", "forearm", "upper_arm"):
        prim = by_name[name]
        rows = pairs[pairs["primitive"] == name]
        for _, row in rows.iloc[:: max(1, len(rows) // 5)].iterrows():
            rot, t = _placement(content, source, name, int(row["time_ns"]))
            p = row[["px", "py", "pz"]].to_numpy(dtype=float)
            if isinstance(prim.shape, Sphere):
                gap = np.linalg.norm(p - t)
            else:
                assert isinstance(prim.shape, Capsule)
                # the capsule as Rerun draws it: offset .. offset + (0, 0, length), entity frame
                shape = content[f"/world/{source}/robot/{_esc(name)}"]
                (offset,) = shape["static:Capsules3D:translations"][0]
                (length,) = shape["static:Capsules3D:lengths"][0]
                (radius,) = shape["static:Capsules3D:radii"][0]
                assert length == pytest.approx(prim.shape.length_m)
                assert radius == pytest.approx(prim.shape.radius_m)
                a = t + rot @ np.asarray(offset)
                b = t + rot @ (np.asarray(offset) + np.array([0.0, 0.0, length]))
                s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
                gap = np.linalg.norm(p - (a + s * (b - a)))
            assert gap == pytest.approx(prim.shape.radius_m, abs=2e-5), (name, row["time_ns"])
            checked += 1
    assert checked >= 10


def test_arrow_is_the_most_critical_pair(analysis: Any, content: dict[str, Any]) -> None:
    ent = content["/world/recorded/critical_arrow"]
    rec = analysis.pairs[analysis.pairs["source"] == "recorded"]
    ratio = (rec["energy_j"] / rec["energy_bound_j"]).to_numpy()  # Ē_j > 0 in this run
    assert (rec["energy_bound_j"] > 0).all()
    worst = rec.iloc[int(np.argmax(ratio))]
    i = ent["time"].index(int(worst["time_ns"]))
    assert ent["Arrows3D:labels"][i] == [worst["pair"]]
    r_max = float(ratio.max())
    expected = RED_RGBA if r_max >= 1 else AMBER_RGBA if r_max >= 0.8 else GREEN_RGBA
    assert ent["Arrows3D:colors"][i] == [expected]
    p = worst[["px", "py", "pz"]].to_numpy(dtype=float)
    np.testing.assert_allclose(ent["Arrows3D:origins"][i][0], p, atol=1e-6)
    vec = np.asarray(ent["Arrows3D:vectors"][i][0])
    r_hj = worst[["rx", "ry", "rz"]].to_numpy(dtype=float)
    np.testing.assert_allclose(vec / np.linalg.norm(vec), r_hj, atol=1e-6)
    assert np.linalg.norm(vec) == pytest.approx(max(float(worst["distance_m"]), 0.05), rel=1e-6)


def test_blueprint_is_saved(rrd: Path) -> None:
    reader = RrdReader(rrd)
    assert [s.application_id for s in reader.recordings()] == ["dsec_replay"]
    bps = reader.blueprints()
    assert len(bps) == 1 and bps[0].application_id == "dsec_replay"
    paths = {c.entity_path for c in reader.stream(store=bps[0]).to_chunks()}
    assert "/viewport" in paths
    views = sum(p.startswith("/view/") and p.count("/") == 2 for p in paths)
    assert views == 4 + 5 * 4  # a 3D view per source + 5 tabs (energy, forces, DI, power, damping) x 4 sources


def test_budget_decimates_and_keeps_top_pairs(
    analysis: Any, primitives: list[Any], rrd: Path, tmp_path: Path
) -> None:
    out = tmp_path / "small.rrd"
    out.write_bytes(b"old")  # replaced atomically
    write_timeline(analysis, out, primitives, max_bytes=1_000_000)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.rrd"]  # no temporary file left
    assert out.stat().st_size < rrd.stat().st_size / 2
    small = _read(out)
    n = len(analysis.run_table.frame)  # 500 Hz -> every 10th sample at 50 Hz
    assert len(small["/world/recorded/robot/ee_sphere"]["time"]) == len(range(0, n, 10))
    logged = _logged_pairs(small, "recorded")
    rec = analysis.pairs[analysis.pairs["source"] == "recorded"]
    peak = (rec["energy_j"] / rec["energy_bound_j"]).groupby(rec["pair"]).max()
    peak = peak.sort_values(ascending=False)
    assert logged == {_esc(p) for p in peak.index[:TOP_PAIRS]}
    assert len(small["/plots/recorded/kinetic_energy_j"]["time"]) == n  # globals stay at full rate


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
