"""One self-contained HTML report of an ``analyze`` run.

:func:`render_html` builds a single document with no external resource: the CSS is inline,
the figures are PNG bytes embedded as ``data:image/png;base64,...`` URIs, there is no script.
Every text that comes from the recording or the user (topic names, body-part and link names,
file paths, configuration values, contact-event fields) goes through :func:`html.escape`, so
a topic named ``<script>alert(1)</script>`` is shown as text and never executed.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

#: (metrics key, column header) of the per-source metrics table, in order; a dotted key
#: (``hazard.peak_danger_index``) reads a nested value.
DEFAULT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("peak_impact_force_n", "peak impact force (N)"),
    ("peak_impact_force_kind", "peak force kind"),
    ("predicted_impact_force_n", "predicted F_imp at impact (N)"),
    ("danger_index_at_impact", "Danger Index at impact (J)"),
    ("hazard.peak_predicted_impact_force_n", "hazard: peak predicted F_imp (N)"),
    ("hazard.peak_danger_index", "hazard: peak Danger Index (J)"),
    ("max_energy_ratio_before_contact", "max E_j/Ē_j before contact (-)"),
    ("time_over_bound_before_contact_s", "time over bound before contact (s)"),
    ("max_kinetic_energy_j", "max kinetic energy (J)"),
    ("completion_time_s", "completion time (s)"),
    ("sparc", "SPARC (-)"),
    ("ldlj", "LDLJ (-)"),
    ("controllable_force_n", "controllable force (N)"),
)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:2em auto;
max-width:70em;padding:0 1em;color:#1a1a1a;line-height:1.45}
h1{font-size:1.6em;border-bottom:2px solid #444;padding-bottom:.2em}
h2{font-size:1.25em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
th,td{border:1px solid #bbb;padding:.3em .6em;text-align:right}
th{background:#eee}
td.k,th.k{text-align:left}
code{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.9em;word-break:break-all}
figure{margin:1em 0}
figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}
ul.topics{columns:2;font-size:.9em}
.na{color:#888}
"""


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _fmt(value: Any) -> str:
    """A metric value as escaped text: floats with 4 significant digits, None as n/a."""
    if value is None:
        return '<span class="na">n/a</span>'
    if isinstance(value, bool):
        return _esc(value)
    if isinstance(value, int):
        return _esc(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return '<span class="na">n/a</span>'
        return _esc(f"{value:.4g}")
    if isinstance(value, (list, tuple)):
        return _esc(f"{len(value)} item(s)")
    return _esc(value)


def _kv_value(value: Any) -> str:
    if isinstance(value, (Mapping, list, tuple)):
        return json.dumps(value, sort_keys=True, default=str)
    return str(value)


def _kv_table(rows: Sequence[tuple[str, Any]]) -> str:
    body = "".join(
        f'<tr><th class="k">{_esc(k)}</th><td class="k"><code>{_esc(_kv_value(v))}</code></td></tr>' for k, v in rows
    )
    return f"<table>{body}</table>"


def _lookup(values: Mapping[str, Any], key: str) -> Any:
    """``values[key]``; a dotted key descends into nested mappings (None when absent)."""
    if key in values:
        return values[key]
    head, _, rest = key.partition(".")
    inner = values.get(head)
    if rest and isinstance(inner, Mapping):
        return _lookup(inner, rest)
    return None


def _metrics_table(sources: Mapping[str, Mapping[str, Any]], columns: Sequence[tuple[str, str]]) -> str:
    head = '<tr><th class="k">source</th>' + "".join(f"<th>{_esc(h)}</th>" for _, h in columns) + "</tr>"
    rows = []
    for source, values in sources.items():
        cells = "".join(f"<td>{_fmt(_lookup(values, key))}</td>" for key, _ in columns)
        rows.append(f'<tr><td class="k">{_esc(source)}</td>{cells}</tr>')
    return f"<table><thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>"


#: Column headers of the per-source contacts table.
CONTACT_HEADERS: tuple[str, ...] = (
    "pair", "body part", "start (s)", "bounces", "impact speed (m/s)", "predicted F_imp at impact (N)",
    "peak force (N)", "F_T (N)",
)  # fmt: skip


def _contact_row(ev: Mapping[str, Any]) -> str:
    raw_limits = ev.get("limits")
    limits: Mapping[str, Any] = raw_limits if isinstance(raw_limits, Mapping) else {}
    peak = _fmt(ev.get("peak_force_n"))
    if ev.get("force_kind") is not None:
        peak += f" ({_esc(ev['force_kind'])})"
    cells = [
        f'<td class="k">{_esc(ev.get("pair", ""))}</td>',
        f'<td class="k">{_esc(ev.get("body_part", ""))}</td>',
        f"<td>{_fmt(ev.get('start_s'))}</td>",
        f"<td>{_fmt(ev.get('bounces'))}</td>",
        f"<td>{_fmt(ev.get('impact_speed_mps'))}</td>",
        f"<td>{_fmt(ev.get('predicted_impact_force_n'))}</td>",
        f"<td>{peak}</td>",
        f"<td>{_fmt(limits.get('f_t_n'))}</td>",
    ]
    return "<tr>" + "".join(cells) + "</tr>"


def _contacts(sources: Mapping[str, Mapping[str, Any]]) -> str:
    parts = []
    head = "".join(f"<th>{_esc(h)}</th>" for h in CONTACT_HEADERS)
    for source, values in sources.items():
        events = [ev for ev in values.get("contacts") or [] if isinstance(ev, Mapping)]
        if not events:
            continue
        body = "".join(_contact_row(ev) for ev in events)
        parts.append(f"<h3>{_esc(source)}</h3><table><tr>{head}</tr>{body}</table>")
    return "".join(parts) if parts else "<p>No contact events.</p>"


def _figure(name: str, png: bytes) -> str:
    if not png.startswith(_PNG_MAGIC):
        msg = f"figure {name!r} is not PNG data"
        raise ValueError(msg)
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{_esc(name)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{_esc(name)}</figcaption></figure>"
    )


def render_html(
    title: str,
    metrics: Mapping[str, Any],
    figures: Mapping[str, bytes],
    topics: Sequence[str],
    *,
    columns: Sequence[tuple[str, str]] = DEFAULT_COLUMNS,
    markdown_rows: Sequence[Sequence[str]] | None = None,
) -> str:
    """The whole report as one HTML document (UTF-8 text, no external reference).

    ``title``: the page title (escaped). ``metrics``: the ``metrics.json`` dictionary (schema 2:
    its ``input``, ``tool``, ``model``, ``body_model``, ``config``, ``warnings``, ``notes`` and
    per-source ``sources`` sections, with each source's ``contacts``, are shown; missing
    sections are skipped). ``figures``: file name -> PNG bytes, embedded in order.
    ``topics``: the recording's topic names (escaped). ``columns``: (metrics key, header) of
    the per-source table. ``markdown_rows``: an optional extra table given as rows of cells
    (the first row is the header), e.g. the rows of ``report.md``'s table split on ``|``.
    Raises ``ValueError`` when a figure is not PNG data.
    """
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_esc(title)}</h1>",
    ]
    sources = metrics.get("sources") or {}
    out.append("<h2>Metrics per source</h2>")
    out.append(_metrics_table(sources, columns) if sources else "<p>No source was analysed.</p>")
    if markdown_rows:
        head, *rest = markdown_rows
        out.append("<table><thead><tr>" + "".join(f"<th>{_esc(c)}</th>" for c in head) + "</tr></thead><tbody>")
        out.extend("<tr>" + "".join(f"<td>{_esc(c)}</td>" for c in row) + "</tr>" for row in rest)
        out.append("</tbody></table>")
    out.append("<h2>Contact events</h2>")
    out.append(_contacts(sources))
    remarks = [("warning", w) for w in metrics.get("warnings") or []] + [("note", n) for n in metrics.get("notes") or []]
    if remarks:
        out.append("<h2>Warnings and notes</h2>")
        out.append("<ul>" + "".join(f"<li>{_esc(kind)}: {_esc(text)}</li>" for kind, text in remarks) + "</ul>")
    if figures:
        out.append("<h2>Figures</h2>")
        out.extend(_figure(name, png) for name, png in figures.items())
    out.append("<h2>Provenance</h2>")
    for section, heading in (("input", "Input"), ("tool", "Tool"), ("model", "Model"), ("body_model", "Body model")):
        block = metrics.get(section)
        if isinstance(block, Mapping):
            out.append(f"<h3>{heading}</h3>")
            out.append(_kv_table([(str(k), v) for k, v in block.items()]))
    config = metrics.get("config")
    if config is not None:
        out.append("<h3>Configuration</h3>")
        out.append(f"<pre><code>{_esc(json.dumps(config, indent=2, sort_keys=True, default=str))}</code></pre>")
    if "schema_version" in metrics:
        out.append(f"<p>metrics schema version {_esc(metrics['schema_version'])}</p>")
    out.append(f"<h3>Recorded topics ({len(topics)})</h3>")
    out.append('<ul class="topics">' + "".join(f"<li><code>{_esc(t)}</code></li>" for t in topics) + "</ul>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
