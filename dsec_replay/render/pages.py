"""The per-run pages: ``report.html``, ``report.md`` and ``audit.md``.

Presentation only: the numbers come from ``metrics.json`` (the analysis), the audit document
and the headline (:mod:`dsec_replay.metrics.verdict`); this module formats them into tables
(pandas: ``to_html`` with escaping on, ``to_markdown``) and fills the jinja2 templates of
``templates/``. Every string from the recording or the user is escaped (HTML by autoescape and
pandas, Markdown by :func:`~dsec_replay.render.templating.md_escape`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from dsec_replay.metrics.names import FORCE_KINDS, METRICS, SOURCES, source_label
from dsec_replay.render.templating import md_escape, render

NA = "n/a"


@dataclass(frozen=True)
class PageFigure:
    """A figure as a page shows it: file name, title, caption and PNG bytes (HTML embeds them)."""

    name: str
    title: str
    caption: str
    png: bytes = b""


def fmt(x: Any, spec: str = ".3g") -> str:
    """A cell: ``n/a`` for missing, ``yes``/``no`` for booleans, numbers by ``spec``."""
    if x is None:
        return NA
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return format(x, spec)
    return str(x)


def _pct(x: Any) -> str:
    return NA if not isinstance(x, (int, float)) else f"{100 * x:.0f} %"


# --------------------------------------------------------------------------- tables (DataFrames of strings)


def verdict_table(head: Mapping[str, Any]) -> pd.DataFrame:
    """Quantities (rows) x sources (columns) on the worst contact's body part."""
    rows = head["sources"]
    cols = {r["label"]: r for r in rows}

    def line(label: str, get: Any) -> dict[str, str]:
        return {"": label, **{name: get(r) for name, r in cols.items()}}

    def contact_cell(r: Mapping[str, Any]) -> str:
        if not r["contact"]:
            return r.get("note", "no contact")
        text = f"{r['pair']} at {fmt(r['start_s'], '.3f')} s"
        if r.get("bounces", 1) and r.get("bounces", 1) > 1:
            text += f" ({r['bounces']} bounces)"
        return text

    def force_cell(r: Mapping[str, Any]) -> str:
        return NA if not r["contact"] else f"{fmt(r['peak_force_n'], '.1f')} ({r['force_kind']})"

    def limit_cell(r: Mapping[str, Any]) -> str:
        if not r["contact"]:
            return NA
        return f"{_pct(r['peak_over_f_qs'])} of F_QS {fmt(r['f_qs_n'], '.0f')} N, {_pct(r['peak_over_f_t'])} of F_T {fmt(r['f_t_n'], '.0f')} N"

    def energy_cell(r: Mapping[str, Any]) -> str:
        if not r["contact"]:
            return NA
        return f"{fmt(r['transferred_energy_j'], '.3f')} of {fmt(r['energy_limit_j'], '.2f')} J ({_pct(r['energy_over_limit'])})"

    def replay_cell(r: Mapping[str, Any]) -> str:
        if not r["counterfactual"]:
            return "as recorded"
        past = r.get("past_recording_s")
        until = fmt(r.get("simulated_until_s"), ".2f")
        return f"to {until} s ({fmt(past, '.2f')} s past the recording)" if past else f"to {until} s"

    table = [
        line("contact (pair, force onset)", contact_cell),
        line("impact speed (m/s)", lambda r: fmt(r.get("impact_speed_mps"), ".3f") if r["contact"] else NA),
        line("peak force (N, kind)", force_cell),
        line("against ISO/TS 15066", limit_cell),
        line("transferred energy against the region's limit", energy_cell),
        line("run", replay_cell),
    ]
    return pd.DataFrame(table)


def source_metrics_table(sources: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """Every per-source metric of :data:`~dsec_replay.metrics.names.METRICS` (rows) x source."""
    out = []
    for key, name in METRICS.items():
        row = {"metric": name.header, "better": name.better.replace("_", " ")}
        present = False
        for s, values in sources.items():
            v = values.get(key) if key in values else _flat(values, key)
            present = present or key in values or _flat(values, key) is not None
            note = values.get(key.removesuffix("_s").removesuffix("_n") + "_note") or values.get(f"{key}_note")
            row[source_label(s)] = fmt(v) if v is not None or not note else f"{NA} ({note})"
        if present:
            out.append(row)
    return pd.DataFrame(out)


def _flat(values: Mapping[str, Any], key: str) -> Any:
    if key.startswith("hazard_"):
        h = values.get("hazard")
        return h.get(key.removeprefix("hazard_")) if isinstance(h, Mapping) else None
    return None


CONTACT_COLUMNS = ("source", "pair", "body part (region)", "start-end (s)", "bounces", "impact speed (m/s)",
                   "predicted F_imp at impact (N)", "peak force (N)", "force kind", "F_QS / F_T (N)",
                   "transferred energy (J)", "energy limit (J)", "Danger Index at impact (J)")  # fmt: skip


def contacts_table(sources: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """One row per contact (bounces counted), the same columns for every source."""
    rows = []
    for s, values in sources.items():
        for c in values.get("contacts") or []:
            lim = c.get("limits") or {}
            rows.append(dict(zip(CONTACT_COLUMNS, (
                source_label(s), c.get("pair"), f"{c.get('body_part')} ({c.get('body_region')})",
                f"{fmt(c.get('start_s'), '.3f')}-{fmt(c.get('end_s'), '.3f')}", fmt(c.get("bounces")),
                fmt(c.get("impact_speed_mps"), ".3f"), fmt(c.get("predicted_impact_force_n"), ".1f"),
                fmt(c.get("peak_force_n"), ".1f"), c.get("force_kind") or NA,
                f"{fmt(lim.get('f_qs_n'), '.0f')} / {fmt(lim.get('f_t_n'), '.0f')}",
                fmt(c.get("transferred_energy_j"), ".3f"), fmt(lim.get("energy_limit_j"), ".2f"),
                fmt(c.get("danger_index"), ".3f"),
            ), strict=True)))  # fmt: skip
    return pd.DataFrame(rows, columns=list(CONTACT_COLUMNS))


def phase_table(sources: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    rows = []
    for s, v in sources.items():
        b = v["energy_bound"]["before_contact"]
        c = v["energy_bound"]["in_contact"]
        rows.append({
            "source": source_label(s),
            "max E_j/Ē_j before contact": fmt(b.get("max_energy_ratio"), ".3f"),
            "pair, time (s)": f"{b['pair']}, {b['time_s']:.3f}" if b.get("pair") else NA,
            "time over bound before contact (s)": fmt(b.get("time_over_bound_s"), ".3f"),
            "max E_j/Ē_j in contact": fmt(c.get("max_energy_ratio"), ".3f"),
            "time over bound in contact (s)": fmt(c.get("time_over_bound_s"), ".3f"),
        })  # fmt: skip
    return pd.DataFrame(rows)


def hazard_table(sources: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    def at(h: Mapping[str, Any], key: str) -> str:
        a = h.get(key)
        return NA if not a else f"{a['pair']}, {a['time_s']:.3f} s, {a['distance_m']:.3f} m"

    rows = []
    for s, v in sources.items():
        h = v.get("hazard") or {}
        rows.append({
            "source": source_label(s),
            "peak predicted F_imp (N)": fmt(h.get("peak_predicted_impact_force_n"), ".1f"),
            "at (pair, time, distance)": at(h, "peak_predicted_impact_force_n_at"),
            "peak Danger Index (J)": fmt(h.get("peak_danger_index"), ".3f"),
            "at": at(h, "peak_danger_index_at"),
        })  # fmt: skip
    return pd.DataFrame(rows)


def braking_table(sources: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    rows = [{
        "source": source_label(s), "pair": r["pair"], "braking (s)": fmt(r["braking_time_s"], ".3f"),
        "dissipated (J)": fmt(r["dissipated_energy_j"], ".3f"), "closest (m)": fmt(r["min_distance_m"], ".3f"),
        "touched": fmt(r["touched"]),
    } for s, v in sources.items() for r in v.get("braking") or []]  # fmt: skip
    return pd.DataFrame(rows, columns=["source", "pair", "braking (s)", "dissipated (J)", "closest (m)", "touched"])


def human_table(metrics: Mapping[str, Any]) -> pd.DataFrame:
    rows = [{"part": h["part"], "region": h["region"], "radius (m)": fmt(h["radius_m"], ".3f"),
             "radius from": h["radius_source"], "region from": h.get("region_source", NA), "track": h["track"]}
            for h in metrics.get("human_model") or []]  # fmt: skip
    return pd.DataFrame(rows)


def geometry_table(model: Mapping[str, Any]) -> pd.DataFrame:
    geometry = model.get("geometry") or []
    if geometry:
        return pd.DataFrame([{"link": g["link"], "geometry": g["description"]} for g in geometry])
    by_link: dict[str, list[str]] = {}
    for p in model.get("primitives") or []:
        by_link.setdefault(p["link"], []).append(f"{p['name']} ({p['shape']})")
    return pd.DataFrame([{"link": k, "geometry": ", ".join(v)} for k, v in by_link.items()])


def sensitivity_table(sens: Mapping[str, Any]) -> pd.DataFrame:
    rows = [{"quantity": k, "nominal": fmt(r.get("nominal"), ".3f"), "min": fmt(r.get("min"), ".3f"),
             "max": fmt(r.get("max"), ".3f")} for k, r in (sens.get("headline") or {}).items() if "min" in r]  # fmt: skip
    return pd.DataFrame(rows, columns=["quantity", "nominal", "min", "max"])


def html_table(df: pd.DataFrame) -> str:
    """A DataFrame as an HTML table (pandas escapes every cell)."""
    return df.to_html(index=False, escape=True, border=0, na_rep=NA)


def md_table(df: pd.DataFrame) -> str:
    """A DataFrame as a Markdown pipe table, every cell Markdown-escaped."""
    if df.empty:
        return "(none)"
    safe = df.map(md_escape)
    safe.columns = [md_escape(c) for c in df.columns]
    return str(safe.to_markdown(index=False, tablefmt="pipe"))


# --------------------------------------------------------------------------- pages


def _context(metrics: Mapping[str, Any], head: Mapping[str, Any], figures: Sequence[PageFigure],
             topics: Sequence[str], table: Any) -> dict[str, Any]:  # fmt: skip
    sources = metrics.get("sources") or {}
    m_input = metrics.get("input") or {}
    sens = metrics.get("sensitivity")
    return {
        "title": f"dsec-replay analysis of {Path(str(m_input.get('path', 'recording'))).name}",
        "subtitle": (f"{m_input.get('format')}, {fmt(m_input.get('duration_s'), '.2f')} s; "
                     f"model {(metrics.get('model') or {}).get('name')}; ISO/TS 15066 body model "
                     f"{(metrics.get('body_model') or {}).get('profile')}"),
        "head": head,
        "verdict_table": table(verdict_table(head)),
        "legend": [(label, text) for key, (label, text) in SOURCES.items() if key in sources],
        "force_kinds": list(FORCE_KINDS.items()),
        "figures": figures,
        "contacts": table(contacts_table(sources)),
        "metrics_table": table(source_metrics_table(sources)),
        "phase_table": table(phase_table(sources)) if sources else "",
        "hazard_table": table(hazard_table(sources)) if sources else "",
        "braking_table": table(braking_table(sources)),
        "human_table": table(human_table(metrics)),
        "geometry_table": table(geometry_table(metrics.get("model") or {})),
        "primitives_source": (metrics.get("model") or {}).get("primitives_source", NA),
        "sensitivity": sens,
        "sensitivity_table": table(sensitivity_table(sens)) if sens else "",
        "warnings": list(metrics.get("warnings") or []),
        "notes": list(metrics.get("notes") or []),
        "provenance": [(k, metrics.get(k)) for k in ("input", "tool", "model", "body_model") if metrics.get(k)],
        "config_json": json.dumps(metrics.get("config"), indent=2, sort_keys=True, default=str),
        "schema_version": metrics.get("schema_version"),
        "topics": list(topics),
        "counterfactual_note": metrics.get("counterfactual_note"),
    }


def run_html(metrics: Mapping[str, Any], head: Mapping[str, Any], figures: Sequence[PageFigure],
             topics: Sequence[str]) -> str:  # fmt: skip
    """``report.html``: one self-contained page (inline CSS, PNGs as data URIs, no script)."""
    ctx = _context(metrics, head, figures, topics, html_table)
    ctx["provenance"] = [(k, html_table(pd.DataFrame([{"key": kk, "value": fmt(vv) if not isinstance(vv, (dict, list))
                          else json.dumps(vv, default=str)} for kk, vv in v.items()]))) for k, v in ctx["provenance"]]  # fmt: skip
    return render("run.html.j2", **ctx)


def run_markdown(metrics: Mapping[str, Any], head: Mapping[str, Any], figures: Sequence[PageFigure],
                 topics: Sequence[str]) -> str:  # fmt: skip
    """``report.md``: the same content as the HTML page, figures linked from ``figures/``."""
    return render("run.md.j2", **_context(metrics, head, figures, topics, md_table))


def audit_table(doc: Mapping[str, Any]) -> pd.DataFrame:
    rows = []
    for e in doc.get("events") or []:
        f, i, cf = e["force"], e["impact"], e["counterfactual"]
        rows.append({
            "#": str(e["id"]), "body part (region)": f"{e['body_part']} ({e['body_region']})",
            "robot link": ", ".join(e["robot_links"]),
            "start-end (s)": f"{fmt(e['start_s'], '.3f')}-{fmt(e['end_s'], '.3f')}",
            "kind": e["classification"]["kind"], "peak force (N)": f"{fmt(f.get('peak_n'), '.1f')} ({f.get('kind')})",
            "limit (N)": fmt(f["limit_n"], ".1f"), "predicted F_imp (N)": fmt(i.get("predicted_f_imp_n"), ".1f"),
            "v_rel (m/s)": fmt(i.get("v_rel_mps")), "v_max (m/s)": fmt(i.get("speed_limit_mps")),
            "E (J)": fmt(i.get("energy_j")), "E limit (J)": fmt(i.get("energy_limit_j")),
            "peak DI (J)": "inf" if e["danger_index_infinite"] else fmt(e["peak_danger_index_j"]),
            "E_j<=Ē_j 1 s before": fmt(e["energy_bound_before_contact"]["held"]),
            "BEC peak (N)": fmt(cf.get("bec", {}).get("peak_force_n"), ".1f"),
            "DSEC-Aware peak (N)": fmt(cf.get("dsec", {}).get("peak_force_n"), ".1f"), "verdict": e["verdict"],
        })  # fmt: skip
    return pd.DataFrame(rows)


def audit_markdown(doc: Mapping[str, Any]) -> str:
    """``audit.md``: the evidence table of the (canonical) audit document."""
    return render("audit.md.j2", doc=doc, events_table=md_table(audit_table(doc)), fmt=fmt)
