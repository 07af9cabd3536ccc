"""The self-contained HTML report (dsec_replay.report.html)."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from dsec_replay.report.html import CONTACT_HEADERS, DEFAULT_COLUMNS, render_html

EVIL = "<script>alert(1)</script>"
VOID = {"meta", "img", "br", "hr", "link", "input", "col", "area", "base", "source", "wbr"}


def _png(color: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1], [0, 1], color=color)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=40)
    plt.close(fig)
    return buf.getvalue()


def _metrics() -> dict[str, Any]:
    contact = {
        "pair": f"ee_sphere~{EVIL}", "robot_link": "ee_link", "body_part": EVIL, "body_region": "hand",
        "start_s": 1.0, "end_s": 1.2, "duration_s": 0.2, "bounces": 2, "impact_time_s": 0.998,
        "impact_speed_mps": 0.21, "m_eff_kg": 2.5, "predicted_impact_force_n": 41.7, "danger_index": 0.05,
        "peak_force_n": 40.2, "force_kind": "measured",
        "limits": {"f_qs_n": 140.0, "f_t_n": 280.0, "energy_limit_j": 0.49},
        "peak_over_f_t": 0.144, "within_transient_limit": True,
    }
    source = {
        "contacts": [contact],
        "worst_contact": contact,
        "peak_impact_force_n": 40.2,
        "peak_impact_force_kind": "measured",
        "peak_impact_force_pair": contact["pair"],
        "predicted_impact_force_n": 41.7,
        "danger_index_at_impact": 0.05,
        "first_contact_s": 1.0,
        "max_energy_ratio_before_contact": 0.93,
        "time_over_bound_before_contact_s": 0.0,
        "hazard": {"peak_predicted_impact_force_n": 55.0, "peak_danger_index": 15.0,
                   "peak_danger_index_at": {"pair": contact["pair"], "time_s": 0.8, "distance_m": 0.2}},
        "max_kinetic_energy_j": 3.2,
        "completion_time_s": None,
        "sparc": -1.52,
        "ldlj": -6.1,
        "controllable_force_n": 15.1,
    }
    return {
        "schema_version": 2,
        "input": {"path": f"/data/{EVIL}.bag", "sha256": "ab" * 32, "format": "ros1", "duration_s": 12.5,
                  "recovered": False},
        "tool": {"name": "dsec-replay", "version": "0.1.0"},
        "model": {"name": "ridgeback_6dof", "urdf_sha256": "cd" * 32, "source": "recording"},
        "config": {"profile": "ridgeback-6dof", "humans": {EVIL: [1.0, 2.0, 0.0]}},
        "warnings": [f"human part {EVIL} without data"],
        "sources": {
            "recorded": source,
            "bec": {**source, "peak_impact_force_n": 95.8, "peak_impact_force_kind": "simulated", "sparc": None},
        },
    }


class _Checker(HTMLParser):
    """Collects tags, attributes and text; checks that every element is closed in order."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.doctype = False

    def handle_decl(self, decl: str) -> None:
        self.doctype = self.doctype or decl.lower() == "doctype html"

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unexpected </{tag}> (open: {self.stack[-3:]})")
        else:
            self.stack.pop()

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _parse(doc: str) -> _Checker:
    checker = _Checker()
    checker.feed(doc)
    checker.close()
    return checker


@pytest.fixture(scope="module")
def doc() -> str:
    figures = {"force_time.png": _png("C0"), f"{EVIL}.png": _png("C1")}
    topics = ["/joint_states", "/wrench", f"/human/{EVIL}", '/a"b&c']
    return render_html(f"analysis of {EVIL}", _metrics(), figures, topics)


def test_structure_parses_cleanly(doc: str) -> None:
    checker = _parse(doc)
    assert checker.doctype
    assert checker.errors == []
    assert checker.stack == []  # every element closed
    names = [t for t, _ in checker.tags]
    assert names.count("html") == 1 and names.count("body") == 1 and names.count("title") == 1
    # metrics table: a header row and one row per source, one cell per column after the source
    rows = re.findall(r"<tr><td class=\"k\">(recorded|bec)</td>((?:<td>.*?</td>)+)</tr>", doc)
    assert [r[0] for r in rows] == ["recorded", "bec"]
    assert all(r[1].count("<td>") == len(DEFAULT_COLUMNS) for r in rows)
    assert "95.8" in rows[1][1] and "40.2" in rows[0][1] and "n/a" in rows[1][1]
    assert "simulated" in rows[1][1] and "measured" in rows[0][1]  # the kind of the peak force
    # nested keys are read: the hazard view's peaks
    assert "<td>55</td>" in rows[0][1] and "<td>15</td>" in rows[0][1]


def test_contacts_table(doc: str) -> None:
    head = "".join(f"<th>{h}</th>" for h in CONTACT_HEADERS)
    assert doc.count(f"<tr>{head}</tr>") == 2  # one table per source with contacts
    row = re.search(r"<tr><td class=\"k\">ee_sphere~[^<]*</td>(.*?)</tr>", doc)
    assert row is not None
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row.group(0))
    assert len(cells) == len(CONTACT_HEADERS)
    assert cells[1] == "&lt;script&gt;alert(1)&lt;/script&gt;"  # body part, escaped
    assert cells[2:] == ["1", "2", "0.21", "41.7", "40.2 (measured)", "280"]


def test_recording_text_is_escaped(doc: str) -> None:
    assert "<script" not in doc.lower()  # the report itself has no script, the data none raw
    assert doc.count("&lt;script&gt;alert(1)&lt;/script&gt;") >= 6  # title x2, topic, path, part, config...
    checker = _parse(doc)
    assert all(tag != "script" for tag, _ in checker.tags)
    text = "".join(checker.text)
    assert f"/human/{EVIL}" in text  # shown as text, exactly
    assert '/a"b&c' in text
    assert '/a&quot;b&amp;c' in doc


def test_everything_embedded(doc: str) -> None:
    checker = _parse(doc)
    images = [attrs for tag, attrs in checker.tags if tag == "img"]
    assert len(images) == 2
    for attrs in images:
        src = attrs["src"] or ""
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG\r\n\x1a\n")
    for tag, attrs in checker.tags:
        for key in ("src", "href"):
            value = attrs.get(key)
            assert value is None or value.startswith("data:"), (tag, key, value)
    assert not re.search(r"(src|href)\s*=\s*\"?(https?:|file:|//)", doc)
    assert "<link" not in doc and "@import" not in doc and "url(" not in doc


def test_provenance_shown(doc: str) -> None:
    text = "".join(_parse(doc).text)
    for needle in ("ab" * 32, "cd" * 32, "dsec-replay", "0.1.0", "ridgeback_6dof", "ros1", "schema version 2"):
        assert needle in text


def test_rejects_non_png() -> None:
    with pytest.raises(ValueError, match="not PNG"):
        render_html("t", _metrics(), {"x.png": b"GIF89a..."}, [])


def test_empty_metrics_still_valid() -> None:
    checker = _parse(render_html("empty", {}, {}, []))
    assert checker.errors == [] and checker.stack == []


CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium") or "") if p and Path(p).exists()), None)


@pytest.mark.skipif(CHROMIUM is None, reason="/usr/bin/chromium is absent (Debian package chromium; .ci/run installs it)")
def test_renders_in_headless_chromium(doc: str, tmp_path: Path) -> None:
    assert CHROMIUM is not None
    page = tmp_path / "report.html"
    page.write_text(doc, encoding="utf-8")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--enable-logging=stderr", "--v=0", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
           page.as_uri()]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    assert "<h1>" in dom and "Metrics per source" in dom
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in dom  # the evil topic is text in the DOM
    assert "<script>alert(1)</script>" not in dom
    assert "Uncaught" not in proc.stderr
    assert not re.search(r"CONSOLE\(\d+\)", proc.stderr), proc.stderr[-2000:]
