"""The PlotJuggler/Foxglove export: Parquet wide tables, JSON MCAP and the two layout files.

The analysis is the real pipeline on ``fixtures/ee_hand_dsec_t000.bag`` (recorded source only,
built once for the module). Every file is read back with an independent reader (pyarrow, the
``mcap`` reader, ``xml.etree``, ``json``) and compared with the analysis tables as
``write_analysis`` stores them (``pairs.parquet``/``robot.parquet``) and with metrics.json.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from dsec_replay.render.export import (
    FOXGLOVE_LAYOUT,
    MCAP_NAME,
    PAIR_COLUMNS,
    PLOTJUGGLER_LAYOUT,
    write_export,
)
from dsec_replay.render.selection import TOP_PAIRS, ranked_pairs

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"


def _no_constant(name: str) -> None:
    raise AssertionError(f"non-finite JSON constant {name}")


@pytest.fixture(scope="module")
def analysis() -> Any:
    if not FIXTURE.exists():
        pytest.skip(f"fixture {FIXTURE.name} missing")
    from dsec_replay.analysis import AnalyzeOptions, analyze_recording

    return analyze_recording(FIXTURE, AnalyzeOptions(counterfactual=False))


@pytest.fixture(scope="module")
def folder(analysis: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export")
    names = write_export(analysis, out / "export")
    assert names == ["run_recorded.parquet", MCAP_NAME, PLOTJUGGLER_LAYOUT, FOXGLOVE_LAYOUT]
    # the tables as write_analysis stores them, read back independently below
    analysis.pairs.to_parquet(out / "pairs.parquet", index=False)
    analysis.robot.to_parquet(out / "robot.parquet", index=False)
    return out


@pytest.fixture(scope="module")
def mcap_content(folder: Path) -> dict[str, Any]:
    from mcap.reader import make_reader

    out: dict[str, Any] = {"messages": defaultdict(list), "times": defaultdict(list), "schemas": {}}
    order = []
    with (folder / "export" / MCAP_NAME).open("rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            out["schemas"][channel.topic] = json.loads(schema.data)
            out["messages"][channel.topic].append(
                json.loads(message.data, parse_constant=_no_constant)
            )
            out["times"][channel.topic].append(message.log_time)
            assert message.publish_time == message.log_time
            order.append(message.log_time)
    assert order == sorted(order)  # written in log-time order
    return out


def test_parquet_equals_the_tables(analysis: Any, folder: Path) -> None:
    wide = pq.read_table(folder / "export" / "run_recorded.parquet").to_pandas()
    robot = pq.read_table(folder / "robot.parquet").to_pandas()
    pairs = pq.read_table(folder / "pairs.parquet").to_pandas()
    robot = robot[robot["source"] == "recorded"].sort_values("time_ns").reset_index(drop=True)
    pairs = pairs[pairs["source"] == "recorded"]
    assert len(wide) == len(robot) == len(analysis.run_table.frame)
    assert wide["time_ns"].tolist() == robot["time_ns"].tolist()
    t0 = analysis.metrics["input"]["start_ns"]
    np.testing.assert_array_equal(wide["time_s"], (robot["time_ns"] - t0) * 1e-9)
    assert wide["time_s"].iloc[0] == 0.0
    for col in robot.columns.drop("source"):
        assert wide[col].tolist() == robot[col].tolist(), col
    n_pairs = 0
    for pair, grp in pairs.groupby("pair"):
        grp = grp.sort_values("time_ns")
        prim, part = str(pair).split("~")
        for col in PAIR_COLUMNS:
            assert wide[f"{prim}/{part}/{col}"].tolist() == grp[col].tolist(), (pair, col)
        n_pairs += 1
    assert n_pairs == 30
    assert wide.shape[1] == 1 + (robot.shape[1] - 1) + n_pairs * len(
        PAIR_COLUMNS
    )  # time_s, no source
    numeric = wide.select_dtypes("number").to_numpy(dtype=float)
    assert np.isfinite(numeric).all()


def test_mcap_messages_equal_rows(analysis: Any, mcap_content: dict[str, Any]) -> None:
    msgs, schemas = mcap_content["messages"], mcap_content["schemas"]
    top = ranked_pairs(analysis, "recorded")[:TOP_PAIRS]
    topics = {"/dsec/recorded/robot", *(f"/dsec/recorded/pair/{p.path}" for p in top)}
    assert set(msgs) == topics
    robot = analysis.robot[analysis.robot["source"] == "recorded"].sort_values("time_ns")
    assert len(msgs["/dsec/recorded/robot"]) == len(robot)
    assert mcap_content["times"]["/dsec/recorded/robot"] == robot["time_ns"].tolist()
    assert [m["contact_force_n"] for m in msgs["/dsec/recorded/robot"]] == robot[
        "contact_force_n"
    ].tolist()
    for topic, records in msgs.items():  # every field is declared in the topic's schema
        props = schemas[topic]["properties"]
        assert all(set(m) <= set(props) for m in records), topic
    (contact,) = analysis.metrics["sources"]["recorded"]["contacts"]
    for p in top:
        rows = analysis.pairs[
            (analysis.pairs["source"] == "recorded") & (analysis.pairs["pair"] == p.pair)
        ]
        rows = rows.sort_values("time_ns")
        records = msgs[f"/dsec/recorded/pair/{p.path}"]
        assert len(records) == len(rows)
        for col in (
            "distance_m",
            "v_proj_mps",
            "energy_j",
            "energy_bound_j",
            "f_imp_n",
            "hazardous",
        ):
            assert [m[col] for m in records] == rows[col].tolist(), (p.pair, col)
        if p.pair == contact["pair"]:
            lim = contact["limits"]
            assert {m["iso_f_t_n"] for m in records} == {lim["f_t_n"]}
            assert {m["iso_f_qs_n"] for m in records} == {lim["f_qs_n"]}
            assert {m["iso_energy_limit_j"] for m in records} == {lim["energy_limit_j"]}
            assert max(m["f_imp_n"] for m in records) == rows["f_imp_n"].max()


def _fields(mcap_content: dict[str, Any]) -> set[str]:
    """Every ``<topic>/<field>`` PlotJuggler builds from the JSON messages."""
    return {
        f"{t}/{k}" for t, records in mcap_content["messages"].items() for m in records for k in m
    }


def test_plotjuggler_layout_names_existing_series(
    folder: Path, mcap_content: dict[str, Any]
) -> None:
    root = ET.parse(folder / "export" / PLOTJUGGLER_LAYOUT).getroot()
    assert root.tag == "root"
    (tabbed,) = root.findall("tabbed_widget")
    assert tabbed.get("parent") == "main_window"
    (splitter,) = tabbed.findall("Tab/Container/DockSplitter")
    areas = splitter.findall("DockArea")
    assert int(splitter.get("count", "0")) == len(areas) == 3
    assert len(splitter.get("sizes", "").split(";")) == 3
    curves = [c.get("name") for c in root.iter("curve")]
    assert curves and set(curves) <= _fields(mcap_content)
    names = {a.get("name"): [c.get("name") for c in a.iter("curve")] for a in areas}
    worst = "/dsec/recorded/pair/ee_sphere/right_hand"
    assert names["distance (m)"] == [f"{worst}/distance_m"]
    assert f"{worst}/iso_f_t_n" in names["F_imp, contact force and ISO limits (N)"]
    assert (
        "/dsec/recorded/robot/contact_force_n" in names["F_imp, contact force and ISO limits (N)"]
    )
    (info,) = root.findall("previouslyLoaded_Datafiles/fileInfo")
    assert info.get("filename") == MCAP_NAME and (folder / "export" / MCAP_NAME).exists()


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return _leaves(node["first"]) + _leaves(node["second"])


def test_foxglove_layout_names_existing_topics(folder: Path, mcap_content: dict[str, Any]) -> None:
    layout = json.loads(
        (folder / "export" / FOXGLOVE_LAYOUT).read_text(), parse_constant=_no_constant
    )
    assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"])
    fields = {t: set(s["properties"]) for t, s in mcap_content["schemas"].items()}
    n = 0
    for panel_id, config in layout["configById"].items():
        assert panel_id.startswith("Plot!")
        for path in config["paths"]:
            topic, field = path["value"].rsplit(".", 1)
            assert topic in mcap_content["messages"] and field in fields[topic], path["value"]
            n += 1
    assert n == len(
        [c for c in ET.parse(folder / "export" / PLOTJUGGLER_LAYOUT).getroot().iter("curve")]
    )
