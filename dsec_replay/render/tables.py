"""Table II / Table III as Markdown, CSV, JSON, LaTeX (booktabs) and HTML, via pandas.

Renders what :mod:`dsec_replay.metrics.tables` computed; formats numbers and nothing else. Every
label, unit and source name comes from :mod:`dsec_replay.metrics.names`. A value that cannot be
given is ``n/a`` with a numbered note (``n/a [1]``) listed under the table; a std over fewer than
2 trials is ``n/a`` (never 0).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd
from markupsafe import Markup

from dsec_replay.metrics.names import METRICS, basis_label, metric_header, source_label, task_label
from dsec_replay.metrics.tables import (
    ABSOLUTE_FLOOR,
    CONTROLLERS,
    RELATIVE_FLOOR,
    TABLE2_METRIC,
    Cell,
    Change,
    Tables,
)
from dsec_replay.render.templating import md_escape

NA = "n/a"
SCHEMA_VERSION = 2
TABLE2_TITLE = f"Table II: {metric_header(TABLE2_METRIC)} per scenario and controller (mean ± std over trials)"
TABLE3_TITLE = "Table III: task performance and safety, BEC against DSEC-Aware (mean ± std over trials)"
IMPROVEMENT_NOTE = (
    "Improvement: positive means DSEC-Aware is better; lower-is-better metrics 100 (baseline − DSEC-Aware) / |baseline|,"
    " higher-is-better ones (SPARC, LDLJ: closer to 0 is smoother; controllable force) 100 (DSEC-Aware − baseline) / |baseline|."
)


def fmt_number(x: float | None) -> str:
    """A number for a table: 1 decimal from 100 up, 2 from 1 up, else 3 significant digits."""
    if x is None:
        return NA
    a = abs(x)
    if a >= 100.0:
        return f"{x:.1f}"
    if a >= 1.0 or a == 0.0:
        return f"{x:.2f}"
    return f"{x:.3g}"


def fmt_pct(x: float | None) -> str:
    """A signed percentage with one decimal (``n/a`` when undefined)."""
    return NA if x is None else f"{x:+.1f} %"


@dataclass
class Notes:
    """Numbered notes of one table (each distinct text once)."""

    texts: list[str] = field(default_factory=list)

    def mark(self, text: str | None) -> str:
        if not text:
            return ""
        if text not in self.texts:
            self.texts.append(text)
        return f" [{self.texts.index(text) + 1}]"


def _cell_text(c: Cell, notes: Notes, pm: str) -> str:
    if c.mean is None:
        return NA + notes.mark(c.note)
    std = fmt_number(c.std) if c.std is not None else NA
    return f"{fmt_number(c.mean)}{pm}{std}" + notes.mark(c.note)


def _change_text(ch: Change, notes: Notes) -> str:
    return fmt_pct(ch.pct) + notes.mark(ch.note)


def _trials(cells: Sequence[Cell]) -> str:
    return "/".join(str(c.n) for c in cells)


def _key_label(key: str) -> str:
    return key.replace("_", " ").capitalize()


def table2_frame(t: Tables, *, pm: str = " ± ", text: Any = str) -> tuple[pd.DataFrame, list[str]]:
    """Table II for display (strings) and its notes. ``text`` escapes values from recordings."""
    notes = Notes()
    unit = METRICS[TABLE2_METRIC].unit
    records = []
    for r in t.table2:
        rec: dict[str, str] = {_key_label(k): text(r.group[k]) for k in t.keys2}
        rec["Task"] = task_label(r.task)
        rec["Basis"] = basis_label(r.basis)
        for c in CONTROLLERS:
            rec[f"{source_label(c)} ({unit})"] = _cell_text(r.cells[c], notes, pm)
        rec["DSEC-Aware vs BEC (%)"] = _change_text(r.vs_bec, notes)
        rec["DSEC-Aware vs FI (%)"] = _change_text(r.vs_fi, notes)
        rec["Trials (n, FI/BEC/DSEC-Aware)"] = _trials([r.cells[c] for c in CONTROLLERS])
        rec[f"ISO/TS 15066 F_T ({unit})"] = ", ".join(f"{text(lim.region)} {fmt_number(lim.f_t_n)}" for lim in r.limits) or NA
        records.append(rec)
    return pd.DataFrame.from_records(records), notes.texts


def table3_frame(t: Tables, *, pm: str = " ± ", text: Any = str) -> tuple[pd.DataFrame, list[str]]:
    """Table III for display (strings) and its notes."""
    notes = Notes()
    records = []
    for r in t.table3:
        rec: dict[str, str] = {_key_label(k): text(r.group[k]) for k in t.keys3}
        rec["Task"] = task_label(r.task)
        rec["Metric"] = metric_header(r.metric)
        rec["Basis"] = basis_label(r.basis)
        rec[source_label("bec")] = _cell_text(r.bec, notes, pm)
        rec[source_label("dsec")] = _cell_text(r.dsec, notes, pm)
        rec["DSEC-Aware vs BEC (%)"] = _change_text(r.change, notes)
        rec["Trials (n, BEC/DSEC-Aware)"] = _trials([r.bec, r.dsec])
        records.append(rec)
    return pd.DataFrame.from_records(records), notes.texts


def _empty(df: pd.DataFrame) -> bool:
    return df.empty or len(df.columns) == 0


def legend_lines() -> list[str]:
    """What the cells mean (same text in every format)."""
    floors = ", ".join(f"{v:g} {u}".strip() if u else f"{v:g} (dimensionless)" for u, v in ABSOLUTE_FLOOR.items())
    return [
        "Cells: mean ± sample standard deviation (ddof = 1) over the trials with a value; std n/a for fewer than 2 trials.",
        "Basis Recorded: the runs recorded under each controller (what the robots did); "
        "Replayed: every run of the group replayed in the simulator under each controller.",
        IMPROVEMENT_NOTE,
        f"No relative change where |baseline| < max({floors}; {RELATIVE_FLOOR:.0%} of the larger magnitude).",
    ]


# ---------------------------------------------------------------- Markdown


def render_md(t: Tables, runs_frame: pd.DataFrame) -> str:
    """``table.md``: Table II, Table III (each with its notes), the legend and the runs."""
    parts = ["# dsec-replay report", ""]
    parts += [f"* {line}" for line in legend_lines()]
    for title, (df, notes) in ((TABLE2_TITLE, table2_frame(t, text=md_escape)),
                               (TABLE3_TITLE, table3_frame(t, text=md_escape))):  # fmt: skip
        parts += ["", f"## {title}", ""]
        parts.append("No run enters this table." if _empty(df) else df.to_markdown(index=False))
        if notes:
            parts += ["", *(f"{i}. {md_escape(n)}" for i, n in enumerate(notes, 1))]
    parts += ["", "## Runs", "", runs_frame.map(md_escape).to_markdown(index=False), ""]
    return "\n".join(parts)


# ---------------------------------------------------------------- CSV


def table2_csv(t: Tables) -> str:
    """``table2.csv``: one row per group and basis, full precision, headers with label and unit."""
    unit = METRICS[TABLE2_METRIC].unit
    records = []
    for r in t.table2:
        rec: dict[str, Any] = {k: r.group[k] for k in t.keys2}
        rec |= {"task": r.task, "basis": basis_label(r.basis), "metric": TABLE2_METRIC,
                "Metric": metric_header(TABLE2_METRIC)}
        for c in CONTROLLERS:
            cell = r.cells[c]
            rec |= {f"{source_label(c)} mean ({unit})": cell.mean, f"{source_label(c)} std ({unit})": cell.std,
                    f"{source_label(c)} n": cell.n, f"{source_label(c)} note": cell.note or ""}  # fmt: skip
        rec |= {"DSEC-Aware vs BEC (%)": r.vs_bec.pct, "DSEC-Aware vs BEC note": r.vs_bec.note or "",
                "DSEC-Aware vs FI (%)": r.vs_fi.pct, "DSEC-Aware vs FI note": r.vs_fi.note or "",
                f"ISO/TS 15066 F_T ({METRICS[TABLE2_METRIC].unit})": "; ".join(f"{x.region} {x.f_t_n!r}" for x in r.limits)}  # fmt: skip
        records.append(rec)
    return pd.DataFrame.from_records(records).to_csv(index=False, lineterminator="\n")


def table3_csv(t: Tables) -> str:
    """``table3.csv``: one row per group, task, metric and basis, full precision."""
    records = []
    for r in t.table3:
        rec: dict[str, Any] = {k: r.group[k] for k in t.keys3}
        rec |= {"task": r.task, "metric": r.metric, "Metric": metric_header(r.metric), "unit": METRICS[r.metric].unit,
                "basis": basis_label(r.basis)}  # fmt: skip
        for src, cell in (("bec", r.bec), ("dsec", r.dsec)):
            rec |= {f"{source_label(src)} mean": cell.mean, f"{source_label(src)} std": cell.std,
                    f"{source_label(src)} n": cell.n, f"{source_label(src)} note": cell.note or ""}  # fmt: skip
        rec |= {"DSEC-Aware vs BEC (%)": r.change.pct, "DSEC-Aware vs BEC note": r.change.note or ""}
        records.append(rec)
    return pd.DataFrame.from_records(records).to_csv(index=False, lineterminator="\n")


# ---------------------------------------------------------------- JSON


def _metric_json(key: str) -> dict[str, Any]:
    m = METRICS[key]
    return {"key": key, "label": m.label, "unit": m.unit, "header": m.header, "better": m.better}


def _cell_json(c: Cell, source: str) -> dict[str, Any]:
    return {"source": source, "label": source_label(source), "n": c.n, "runs": c.runs, "mean": c.mean, "std": c.std,
            "note": c.note}  # fmt: skip


def _change_json(ch: Change) -> dict[str, Any]:
    return {"pct": ch.pct, "note": ch.note}


def tables_json(t: Tables, meta: Mapping[str, Any]) -> dict[str, Any]:
    """``table.json`` content (``schema_version`` 2; keys in docs/report.md)."""
    return {
        "schema_version": SCHEMA_VERSION,
        **meta,
        "floors": {"absolute": ABSOLUTE_FLOOR, "relative": RELATIVE_FLOOR},
        "table2": {
            "title": TABLE2_TITLE,
            "metric": _metric_json(TABLE2_METRIC),
            "group_keys": t.keys2,
            "rows": [
                {"group": r.group, "task": r.task, "basis": r.basis, "basis_label": basis_label(r.basis),
                 "cells": {c: _cell_json(r.cells[c], c) for c in CONTROLLERS},
                 "dsec_vs_bec": _change_json(r.vs_bec), "dsec_vs_fi": _change_json(r.vs_fi),
                 "f_t_n": [{"region": x.region, "f_t_n": x.f_t_n} for x in r.limits]}
                for r in t.table2
            ],
        },
        "table3": {
            "title": TABLE3_TITLE,
            "group_keys": t.keys3,
            "rows": [
                {"group": r.group, "task": r.task, "metric": _metric_json(r.metric), "basis": r.basis,
                 "basis_label": basis_label(r.basis), "bec": _cell_json(r.bec, "bec"), "dsec": _cell_json(r.dsec, "dsec"),
                 "dsec_vs_bec": _change_json(r.change)}
                for r in t.table3
            ],
        },
    }


def render_json(doc: Mapping[str, Any]) -> str:
    """JSON text (non-finite values must already be null)."""
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


# ---------------------------------------------------------------- LaTeX

_TEX_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
    "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "<": r"\textless{}", ">": r"\textgreater{}",
    "±": r"$\pm$", "−": "-", "Ē": r"$\bar{E}$",
}  # fmt: skip


def tex_escape(text: Any) -> str:
    """Escape LaTeX special characters (``_`` -> ``\\_`` ...); ``±`` becomes ``$\\pm$``."""
    return "".join(_TEX_ESCAPES.get(ch, ch) for ch in str(text))


def _tex_table(df: pd.DataFrame, notes: list[str], title: str, label: str) -> str:
    if _empty(df):
        return f"% {tex_escape(title)}: no run enters this table\n"
    body = df.map(tex_escape)
    body.columns = [tex_escape(c) for c in df.columns]
    spec = "".join("l" if i < len(df.columns) - 5 else "r" for i in range(len(df.columns)))
    tex: str = body.to_latex(index=False, escape=False, column_format=spec, caption=tex_escape(title), label=label,
                             position="htbp")  # fmt: skip
    tex = tex.replace("\\begin{table}[htbp]\n", "\\begin{table}[htbp]\n\\centering\n\\scriptsize\n", 1)
    if notes:
        lines = "\\par\n".join(f"[{i}] {tex_escape(n)}" for i, n in enumerate(notes, 1))
        tex = tex.replace("\\end{table}", f"\\par\\smallskip\\raggedright\\tiny\n{lines}\n\\end{{table}}", 1)
    return tex


def render_tex(t: Tables) -> str:
    """``table.tex``: Table II and Table III as booktabs floats (``\\usepackage{booktabs}``)."""
    legend = " ".join(tex_escape(line) for line in legend_lines())
    df2, n2 = table2_frame(t)
    df3, n3 = table3_frame(t)
    return "\n".join([
        "% dsec-replay report: Table II and Table III; needs \\usepackage{booktabs}",
        f"% {legend}",
        _tex_table(df2, n2, TABLE2_TITLE, "tab:dsec-replay-table2"),
        _tex_table(df3, n3, TABLE3_TITLE, "tab:dsec-replay-table3"),
    ])  # fmt: skip


# ---------------------------------------------------------------- HTML


def html_table(df: pd.DataFrame) -> Markup:
    """A DataFrame as an HTML table (pandas escapes every cell and header)."""
    return Markup(df.to_html(index=False, escape=True, border=0, na_rep=NA))


def html_context(t: Tables, runs_frame: pd.DataFrame) -> dict[str, Any]:
    """The tables of ``batch.html.j2`` (HTML from pandas, escaped) with their notes."""
    df2, n2 = table2_frame(t)
    df3, n3 = table3_frame(t)
    return {
        "legend": legend_lines(),
        "tables": [
            {"title": TABLE2_TITLE, "html": None if _empty(df2) else html_table(df2), "notes": n2},
            {"title": TABLE3_TITLE, "html": None if _empty(df3) else html_table(df3), "notes": n3},
        ],
        "runs_html": html_table(runs_frame),
    }
