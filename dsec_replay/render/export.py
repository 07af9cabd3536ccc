"""The run table for PlotJuggler and Foxglove users (docs/timeline.md, "Export").

:func:`write_export` writes into a folder:

* ``run_<source>.parquet``, one wide table per source: ``time_s`` (s since the recording's
  start, metrics.json ``input.start_ns``), ``time_ns`` (ns since the Unix epoch), the ``robot``
  table columns, then for every pair its ``PAIR_COLUMNS`` of the ``pairs`` table renamed
  ``<primitive>/<part>/<column>`` (``ee_sphere/right_hand/distance_m``; the names carry their
  unit). The values are those of ``robot.parquet``/``pairs.parquet`` unchanged.
* ``run.mcap``: JSON-encoded messages (message encoding ``json``, schema encoding
  ``jsonschema``), log and publish time = ``time_ns``: ``/dsec/<source>/robot`` (one message per
  robot row: ``time_s`` and the numeric and boolean robot columns) and
  ``/dsec/<source>/pair/<primitive>/<part>`` for the ``TOP_PAIRS`` pairs of each source the
  timeline ranks (one message per row: ``time_s``, the pair's ``PAIR_COLUMNS`` and the
  ISO/TS 15066 limits ``iso_f_qs_n``, ``iso_f_t_n`` (N) and ``iso_energy_limit_j`` (J) of its
  body region). A missing value is left out of its message (JSON has no NaN).
* ``plotjuggler_layout.xml``: PlotJuggler 3 layout (tabbed_widget / Tab / DockSplitter /
  DockArea / plot / curve) of the worst pair of each source: distance, energy vs bound and the
  energy limit, force vs the force limits; it names ``run.mcap`` as the data file to load.
  PlotJuggler names a JSON field ``<topic>/<field>``.
* ``foxglove_layout.json``: a Foxglove layout (``configById`` of Plot panels with message
  paths ``<topic>.<field>``, ``layout`` as a mosaic tree) with the same three plots.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from dsec_replay.errors import UsageError
from dsec_replay.metrics.names import source_label
from dsec_replay.render.selection import (
    TOP_PAIRS,
    PairInfo,
    pairs_by_source,
    path_part,
    ranked_pairs,
    source_order,
)

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis

MCAP_NAME = "run.mcap"
PLOTJUGGLER_LAYOUT = "plotjuggler_layout.xml"
FOXGLOVE_LAYOUT = "foxglove_layout.json"
#: pairs-table columns exported per pair (Parquet: every pair; run.mcap: the top pairs). The
#: closest points, directions and the other columns stay in pairs.parquet.
PAIR_COLUMNS = (
    "distance_m", "v_proj_mps", "v_rel_mps", "m_eff_kg", "energy_j", "energy_bound_j",
    "d_dsec_nspm", "p_ext_w", "p_damp_w", "f_imp_n", "danger_index_j", "danger_threshold_j",
    "binding", "hazardous",
)  # fmt: skip
#: Message fields of the ISO/TS 15066 limits -> the PairInfo.limits key.
LIMIT_FIELDS = {
    "iso_f_qs_n": "f_qs_n",
    "iso_f_t_n": "f_t_n",
    "iso_energy_limit_j": "energy_limit_j",
}
#: The layouts' plots: title -> pair-topic fields (robot-topic fields after a "robot:" prefix).
PLOTS: dict[str, tuple[str, ...]] = {
    "distance (m)": ("distance_m",),
    "E_j, Ē_j and ISO energy limit (J)": ("energy_j", "energy_bound_j", "iso_energy_limit_j"),
    "F_imp, contact force and ISO limits (N)": (
        "f_imp_n", "robot:contact_force_n", "iso_f_qs_n", "iso_f_t_n"),
}  # fmt: skip
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#7f7f7f", "#e377c2")


def parquet_name(source: str) -> str:
    return f"run_{path_part(source)}.parquet"


def robot_topic(source: str) -> str:
    return f"/dsec/{path_part(source)}/robot"


def pair_topic(source: str, info: PairInfo) -> str:
    return f"/dsec/{path_part(source)}/pair/{info.path}"


def _t0_ns(analysis: Analysis, robot: pd.DataFrame) -> int:
    start = (analysis.metrics.get("input") or {}).get("start_ns")
    return int(start) if start is not None else int(robot["time_ns"].min())


def wide_table(analysis: Analysis, source: str, pairs: pd.DataFrame) -> pd.DataFrame:
    """The wide run table of one source (see the module docstring)."""
    robot = analysis.robot[analysis.robot["source"] == source].sort_values("time_ns")
    robot = robot.drop(columns=["source"]).reset_index(drop=True)
    t0 = _t0_ns(analysis, robot)
    head = pd.DataFrame({"time_s": (robot["time_ns"].to_numpy(dtype=np.int64) - t0) * 1e-9})
    blocks = [head, robot]
    values = [c for c in PAIR_COLUMNS if c in pairs]
    times = robot["time_ns"].to_numpy(dtype=np.int64)
    for (prim, part), grp in pairs.groupby(["primitive", "body_part"], sort=True):
        block = grp.drop_duplicates("time_ns").set_index("time_ns")[values].reindex(times)
        block.columns = [f"{path_part(str(prim))}/{path_part(str(part))}/{c}" for c in values]
        blocks.append(block.reset_index(drop=True))
    return pd.concat(blocks, axis=1)


def _json_type(series: pd.Series) -> str | None:
    if pd.api.types.is_bool_dtype(series):
        return "boolean"
    if pd.api.types.is_numeric_dtype(series):
        return "number"
    return None


def _schema(title: str, fields: dict[str, str]) -> bytes:
    props = {k: {"type": v} for k, v in fields.items()}
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


def _messages(frame: pd.DataFrame, fields: dict[str, str], extra: dict[str, float]) -> list[bytes]:
    """One JSON object per row: the ``fields`` of ``frame`` (non-finite numbers left out), then
    ``extra``. Numbers are written with ``repr`` (the shortest text that reads back exactly)."""
    parts: list[list[str]] = []
    for k, kind in fields.items():
        key = json.dumps(k)
        if kind == "boolean":
            arr = frame[k].to_numpy(dtype=bool)
            parts.append(np.where(arr, f"{key}:true", f"{key}:false").tolist())
        else:
            vals = frame[k].to_numpy(dtype=float).tolist()
            parts.append([f"{key}:{v!r}" if math.isfinite(v) else "" for v in vals])
    tail = "".join(f",{json.dumps(k)}:{float(v)!r}" for k, v in extra.items())
    rows = zip(*parts, strict=True) if parts else ([] for _ in range(len(frame)))
    return [
        ("{" + ",".join(p for p in row if p) + tail + "}").replace("{,", "{").encode()
        for row in rows
    ]


def _write_mcap(
    analysis: Analysis, path: Path, sources: list[str], by_source: dict[str, pd.DataFrame],
    top: dict[str, list[PairInfo]],
) -> None:  # fmt: skip
    from mcap.writer import CompressionType, Writer

    queue: list[tuple[np.ndarray, int, list[bytes]]] = []  # (time_ns, channel, messages)
    with path.open("wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="", library="dsec-replay")

        def channel(topic: str, fields: dict[str, str]) -> int:
            schema = writer.register_schema(topic, "jsonschema", _schema(topic, fields))
            return writer.register_channel(topic, "json", schema)

        for source in sources:
            robot = analysis.robot[analysis.robot["source"] == source].sort_values("time_ns")
            t = robot["time_ns"].to_numpy(dtype=np.int64)
            robot = robot.assign(time_s=(t - _t0_ns(analysis, robot)) * 1e-9)
            fields = {
                c: kind for c in robot.columns if c != "time_ns" and (kind := _json_type(robot[c]))
            }
            fields = {"time_s": "number", **{k: v for k, v in fields.items() if k != "time_s"}}
            queue.append((t, channel(robot_topic(source), fields), _messages(robot, fields, {})))
            pairs = by_source.get(source)
            if pairs is None:
                continue
            wanted = pairs[pairs["pair"].isin({p.pair for p in top[source]})]
            groups = {str(k): g for k, g in wanted.groupby("pair", sort=False)}
            for info in top[source]:
                grp = groups[info.pair].sort_values("time_ns")
                tp = grp["time_ns"].to_numpy(dtype=np.int64)
                grp = grp.assign(time_s=(tp - _t0_ns(analysis, robot)) * 1e-9)
                fields = {
                    c: kind for c in PAIR_COLUMNS if c in grp and (kind := _json_type(grp[c]))
                }
                fields = {"time_s": "number", **{k: v for k, v in fields.items() if k != "time_s"}}
                limits = {
                    f: float(info.limits[k]) for f, k in LIMIT_FIELDS.items() if k in info.limits
                }
                schema_fields = {**fields, **dict.fromkeys(limits, "number")}
                ch = channel(pair_topic(source, info), schema_fields)
                queue.append((tp, ch, _messages(grp, fields, limits)))
        # write in time order (a reader plays the file in log-time order)
        order = sorted(
            ((int(t), ch, i) for times, ch, _ in queue for i, t in enumerate(times)),
        )
        data = {ch: msgs for _, ch, msgs in queue}
        seq: dict[int, int] = {}
        for t_ns, ch, i in order:
            seq[ch] = seq.get(ch, 0) + 1
            writer.add_message(
                ch, log_time=t_ns, data=data[ch][i], publish_time=t_ns, sequence=seq[ch]
            )
        writer.finish()


def _series(
    sources: Iterable[str], worst: dict[str, PairInfo], fields: tuple[str, ...]
) -> list[tuple[str, str, str]]:
    """(topic, field, label) of each plotted series, the worst pair of each source."""
    out = []
    for s in sources:
        if s not in worst:
            continue
        for f in fields:
            if f.startswith("robot:"):
                out.append(
                    (robot_topic(s), f[len("robot:") :], f"{source_label(s)} {f[len('robot:') :]}")
                )
            elif f not in LIMIT_FIELDS or LIMIT_FIELDS[f] in worst[s].limits:
                out.append((pair_topic(s, worst[s]), f, f"{source_label(s)} {worst[s].path} {f}"))
    return out


def plotjuggler_layout(sources: list[str], worst: dict[str, PairInfo]) -> str:
    """PlotJuggler 3 layout XML: one tab, the ``PLOTS`` stacked, ``run.mcap`` as data file."""
    root = ET.Element("root")
    tabbed = ET.SubElement(root, "tabbed_widget", {"name": "Main Window", "parent": "main_window"})
    tab = ET.SubElement(tabbed, "Tab", tab_name="dsec-replay", containers="1")
    n = len(PLOTS)
    splitter = ET.SubElement(ET.SubElement(tab, "Container"), "DockSplitter", orientation="-",
                             count=str(n), sizes=";".join([f"{1.0 / n:.6f}"] * n))  # fmt: skip
    for title, fields in PLOTS.items():
        area = ET.SubElement(splitter, "DockArea", name=title)
        plot = ET.SubElement(
            area, "plot", style="Lines", mode="TimeSeries", flip_x="false", flip_y="false"
        )
        ET.SubElement(plot, "range", left="0", right="1", bottom="0", top="1")
        ET.SubElement(plot, "limitY")
        for k, (topic, field, _label) in enumerate(_series(sources, worst, fields)):
            ET.SubElement(plot, "curve", name=f"{topic}/{field}", color=_COLORS[k % len(_COLORS)])
    ET.SubElement(tabbed, "currentTabIndex", index="0")
    ET.SubElement(root, "use_relative_time_offset", enabled="1")
    ET.SubElement(root, "Plugins")
    files = ET.SubElement(root, "previouslyLoaded_Datafiles")
    info = ET.SubElement(files, "fileInfo", filename=MCAP_NAME, prefix="")
    ET.SubElement(info, "plugin", ID="DataLoad MCAP")
    ET.SubElement(root, "customMathEquations")
    ET.SubElement(root, "snippets")
    ET.indent(root, space=" ")
    return "<?xml version='1.0' encoding='UTF-8'?>\n" + ET.tostring(root, encoding="unicode") + "\n"


def foxglove_layout(sources: list[str], worst: dict[str, PairInfo]) -> dict[str, Any]:
    """Foxglove layout: a Plot panel per ``PLOTS`` entry, stacked (a mosaic ``column`` tree)."""
    config: dict[str, Any] = {}
    ids = []
    for k, (title, fields) in enumerate(PLOTS.items()):
        pid = f"Plot!dsec{k}"
        ids.append(pid)
        paths = [
            {"value": f"{topic}.{field}", "label": label, "enabled": True,
             "timestampMethod": "receiveTime", "color": _COLORS[j % len(_COLORS)]}
            for j, (topic, field, label) in enumerate(_series(sources, worst, fields))
        ]  # fmt: skip
        config[pid] = {"foxglovePanelTitle": title, "paths": paths, "showLegend": True,
                       "legendDisplay": "floating", "xAxisVal": "timestamp"}  # fmt: skip

    def tree(rest: list[str]) -> Any:
        if len(rest) == 1:
            return rest[0]
        return {"first": rest[0], "second": tree(rest[1:]), "direction": "column",
                "splitPercentage": round(100.0 / len(rest), 3)}  # fmt: skip

    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": tree(ids)}  # fmt: skip


def write_export(analysis: Analysis, folder: Path) -> list[str]:
    """Write the export files (module docstring) into ``folder``; return their names, relative
    to ``folder``, in the order written.

    Raises:
        UsageError: the folder or a file cannot be written.
    """
    folder = Path(folder)
    sources = source_order(analysis)
    by_source = pairs_by_source(analysis)
    empty = analysis.source_pairs("")  # no source of that name: the columns, no rows
    top = {s: ranked_pairs(analysis, s, by_source.get(s, empty))[:TOP_PAIRS] for s in sources}
    worst = {s: t[0] for s, t in top.items() if t}
    written: list[str] = []
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for s in sources:
            name = parquet_name(s)
            wide_table(analysis, s, by_source.get(s, empty)).to_parquet(
                folder / name, index=False, compression="zstd"
            )
            written.append(name)
        _write_mcap(analysis, folder / MCAP_NAME, sources, by_source, top)
        written.append(MCAP_NAME)
        (folder / PLOTJUGGLER_LAYOUT).write_text(
            plotjuggler_layout(sources, worst), encoding="utf-8"
        )
        written.append(PLOTJUGGLER_LAYOUT)
        text = json.dumps(foxglove_layout(sources, worst), indent=2, ensure_ascii=False) + "\n"
        (folder / FOXGLOVE_LAYOUT).write_text(text, encoding="utf-8")
        written.append(FOXGLOVE_LAYOUT)
    except OSError as err:
        msg = f"cannot write the export into {folder}: {err.strerror or err}"
        raise UsageError(msg) from err
    return written


#: The name the brief gave: the same function.
export_run = write_export
