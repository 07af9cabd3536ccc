"""The per-run pages (dsec_replay.render.pages, templates run.html.j2 / run.md.j2) and the headline
(dsec_replay.metrics.verdict): verdict first, escaped, self-contained, rendered by Chromium."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.metrics.verdict import headline, worst_event
from dsec_replay.render.pages import PageFigure, audit_markdown, run_html, run_markdown
from dsec_replay.render.templating import md_escape

EVIL = "<img src=x onerror=alert(1)>"
SCRIPT = "<script>alert(1)</script>"
VOID = {"meta", "img", "br", "hr", "link", "input", "col", "area", "base", "source", "wbr"}
MAGENTA = (1.0, 0.0, 1.0)


def _png(color: tuple[float, float, float] | str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4, 2))
    ax.fill_between([0, 1], [0, 0], [1, 1], color=color)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    plt.close(fig)
    return buf.getvalue()


def _contact(part: str, peak: float, start: float, kind: str) -> dict[str, Any]:
    return {
        "pair": f"ee_sphere~{part}", "robot_link": "ee_link", "body_part": part, "body_region": "hand",
        "start_s": start, "end_s": start + 0.2, "duration_s": 0.2, "bounces": 3, "impact_time_s": start - 0.01,
        "impact_speed_mps": 0.21, "m_eff_kg": 2.5, "predicted_impact_force_n": 41.7, "danger_index": 0.05,
        "transferred_energy_j": 0.05, "peak_force_n": peak, "force_kind": kind,
        "limits": {"f_qs_n": 140.0, "f_t_n": 280.0, "energy_limit_j": 0.49},
    }  # fmt: skip


def _source(peak: float, kind: str, start: float = 1.0, until: float | None = None) -> dict[str, Any]:
    c = _contact(EVIL, peak, start, kind)
    return {
        "contacts": [c], "worst_contact": c, "peak_impact_force_n": peak, "peak_impact_force_kind": kind,
        "predicted_impact_force_n": 41.7, "danger_index_at_impact": 0.05, "first_contact_s": start,
        "max_energy_ratio_before_contact": 0.93, "time_over_bound_before_contact_s": 0.0,
        "energy_bound": {"before_contact": {"max_energy_ratio": 0.93, "pair": c["pair"], "time_s": 0.9,
                                            "time_over_bound_s": 0.0},
                         "in_contact": {"max_energy_ratio": 1.2, "time_over_bound_s": 0.1}},
        "hazard": {"peak_predicted_impact_force_n": 55.0, "peak_danger_index": 15.0,
                   "peak_danger_index_at": {"pair": c["pair"], "time_s": 0.8, "distance_m": 0.2}},
        "braking": [], "max_kinetic_energy_j": 3.2, "completion_time_s": None, "sparc": -1.52, "ldlj": -6.1,
        "controllable_force_n": None, "simulated_until_s": until,
    }  # fmt: skip


def _metrics() -> dict[str, Any]:
    return {
        "schema_version": 2,
        "input": {"path": f"/data/b`{EVIL}`.bag", "sha256": "ab" * 32, "format": "ros1-bag", "duration_s": 1.5},
        "tool": {"name": "dsec-replay", "version": "0.1.0"},
        "model": {"name": "ridgeback_6dof", "urdf_sha256": "cd" * 32, "source": "recording", "primitives": []},
        "body_model": {"profile": "iso15066"},
        "human_model": [{"part": EVIL, "region": "hand", "radius_m": 0.04, "radius_source": "run_info",
                         "track": "topic"}],
        "config": {"profile": "ridgeback-6dof", "humans": {EVIL: [1.0, 2.0, 0.0]}},
        "warnings": [f"human part {SCRIPT} without data"],
        "notes": [],
        "sources": {"recorded": _source(160.0, "measured"), "fi": _source(180.0, "simulated", 0.9, 1.4),
                    "bec": _source(95.8, "simulated", 1.7, 1.9), "dsec": _source(40.2, "simulated", 1.1, 1.5)},
    }  # fmt: skip


def _audit(verdict: str = "FAIL") -> dict[str, Any]:
    def event(i: int, v: str, peak: float, limit: float) -> dict[str, Any]:
        return {"id": i, "verdict": v, "body_part": EVIL, "body_region": "hand", "robot_link": "ee_link",
                "robot_links": ["ee_link"], "onset_pair": f"ee_sphere~{EVIL}", "start_s": 0.99 + i, "end_s": 1.2 + i,
                "classification": {"kind": "quasi-static", "reason": "long"},
                "force": {"peak_n": peak, "kind": "measured", "limit_n": limit, "source": "wrist"},
                "impact": {"v_rel_mps": 0.2, "energy_j": 0.05, "energy_limit_j": 0.49},
                "counterfactual": {"bec": {"peak_force_n": 95.8}, "dsec": {"peak_force_n": 40.2}},
                "danger_index_infinite": False, "peak_danger_index_j": 1.0,
                "energy_bound_before_contact": {"held": True}, "reasons": [f"peak {peak} N > {limit} N"] if v == "FAIL"
                else [], "also_inconclusive": [], "notes": []}  # fmt: skip

    events = [event(1, "PASS", 100.0, 140.0), event(2, verdict, 160.0, 140.0)]
    return {"overall": {"verdict": verdict, "events": 2, "counts": {"PASS": 1, verdict: 1}, "notes": []},
            "events": events, "input": {"name": f"b`{EVIL}`.bag", "sha256": "ab" * 32, "format": "ros1-bag",
                                        "duration_s": 1.5, "recovered": False, "truncated": False},
            "command": f"dsec-replay audit {EVIL}", "tool": {"name": "dsec-replay", "version": "0.1.0"},
            "model": {"name": "m", "urdf_sha256": "cd" * 32}, "config": {"body_model": "iso15066"}}  # fmt: skip


class _Checker(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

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
    c = _Checker()
    c.feed(doc)
    c.close()
    return c


@pytest.fixture(scope="module")
def head() -> dict[str, Any]:
    return headline(_metrics(), _audit())


@pytest.fixture(scope="module")
def page(head: dict[str, Any]) -> str:
    figs = [PageFigure("force.png", "Contact force", f"caption about {EVIL}", _png(MAGENTA))]
    return run_html(_metrics(), head, figs, ["/joint_states", f"/human/{EVIL}"])


def test_worst_event_is_the_deciding_one() -> None:
    events = _audit()["events"]
    assert worst_event(events)["id"] == 2  # FAIL beats PASS even with a lower ratio elsewhere
    events[1]["verdict"] = "PASS"
    assert worst_event(events)["id"] == 2  # then the larger peak / limit: 160/140 > 100/140


def test_headline_numbers(head: dict[str, Any]) -> None:
    assert head["verdict"] == "FAIL"
    assert head["sentence"].startswith("FAIL: 1 of 2 contact(s) outside the ISO/TS 15066 limits")
    assert "160.0 N (measured) against F_QS 140 N" in head["sentence"]
    assert "BEC 95.8 N, DSEC-Aware 40.2 N (simulated)" in head["sentence"]
    rows = {r["source"]: r for r in head["sources"]}
    assert rows["recorded"]["peak_over_f_qs"] == pytest.approx(160.0 / 140.0)
    assert rows["dsec"]["peak_over_f_t"] == pytest.approx(40.2 / 280.0)
    assert rows["bec"]["past_recording_s"] == pytest.approx(0.4)  # replay to 1.9 s of a 1.5 s recording
    assert rows["dsec"]["past_recording_s"] is None
    assert head["worst"]["energy_j"] == 0.05 and head["worst"]["energy_limit_j"] == 0.49


def test_no_contact_headline() -> None:
    audit = {"overall": {"verdict": "PASS", "events": 0, "counts": {"PASS": 0},
                         "notes": ["no contact: no body part came within 5 mm of the robot"]}, "events": []}
    metrics = _metrics()
    for s in metrics["sources"].values():
        s["contacts"], s["worst_contact"] = [], None
    h = headline(metrics, audit)
    assert h["sentence"] == "PASS: no contact: no body part came within 5 mm of the robot."
    assert all(not r["contact"] for r in h["sources"])


def test_verdict_comes_first_and_structure_is_clean(page: str) -> None:
    c = _parse(page)
    assert c.errors == [] and c.stack == []
    text = "".join(c.text)
    assert text.index("FAIL") < text.index("Sources") < text.index("Evidence") < text.index("Details")
    assert text.index("Details") < text.index("Provenance")
    assert 'href="audit.md"' in page and 'href="audit.json"' in page
    for label in ("Recorded", "FI", "BEC", "DSEC-Aware"):
        assert f"<th>{label}</th>" in page


def test_recording_strings_are_escaped(page: str) -> None:
    assert "<img src=x" not in page and "<script>" not in page
    assert "&lt;img src=x onerror=alert(1)&gt;" in page
    c = _parse(page)
    assert all(tag != "script" for tag, _ in c.tags)
    imgs = [a for t, a in c.tags if t == "img"]
    assert len(imgs) == 1 and (imgs[0]["src"] or "").startswith("data:image/png;base64,")
    assert base64.b64decode((imgs[0]["src"] or "").split(",", 1)[1]).startswith(b"\x89PNG")
    assert not re.search(r"(src|href)\s*=\s*\"?(https?:|file:|//)", page)


def test_markdown_escaped_as_rendered_by_a_markdown_renderer(head: dict[str, Any]) -> None:
    md = run_markdown(_metrics(), head, [PageFigure("force.png", "Contact force", EVIL)], [])
    audit_md = audit_markdown(_audit())
    markdown_it = pytest.importorskip("markdown_it", reason="markdown-it-py is not installed")
    for text in (md, audit_md):
        html = markdown_it.MarkdownIt("commonmark", {"html": True}).enable("table").render(text)
        assert "<img src=x" not in html and "<script>" not in html
        assert "&lt;img src=x onerror=alert(1)&gt;" in html
    assert md_escape("a_b _c_ `d` ~e~ |") == r"a_b \_c\_ \`d\` \~e\~ \|"


CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium") or "") if p and Path(p).exists()), None)


@pytest.mark.skipif(CHROMIUM is None, reason="/usr/bin/chromium is absent (Debian package chromium; .ci/run installs it)")
def test_rendered_in_headless_chromium(page: str, tmp_path: Path) -> None:
    """Chromium renders the page: no console error, the evil strings are text, and a screenshot shows
    the verdict block (the FAIL colour in the top of the page) and the figure (its magenta fill)."""
    assert CHROMIUM is not None
    import matplotlib.image as mpimg

    html = tmp_path / "report.html"
    html.write_text(page, encoding="utf-8")
    base = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--enable-logging=stderr", "--v=0", f"--user-data-dir={tmp_path / 'profile'}", "--hide-scrollbars"]  # fmt: skip
    dom = subprocess.run([*base, "--dump-dom", html.as_uri()], capture_output=True, text=True, timeout=90, check=False)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert "&lt;img src=x onerror=alert(1)&gt;" in dom.stdout and "<img src=x" not in dom.stdout
    assert "Uncaught" not in dom.stderr and not re.search(r"CONSOLE\(\d+\)", dom.stderr), dom.stderr[-2000:]
    shot = tmp_path / "shot.png"
    proc = subprocess.run([*base, f"--screenshot={shot}", "--window-size=1200,2200", html.as_uri()],
                          capture_output=True, text=True, timeout=90, check=False)  # fmt: skip
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    img = mpimg.imread(str(shot))[..., :3]
    fail = np.array([0xB3, 0x26, 0x1E]) / 255.0  # --fail of style.css: verdict border and badge
    near_fail = np.all(np.abs(img - fail) < 0.06, axis=2)
    rows_fail = np.nonzero(near_fail.any(axis=1))[0]
    assert len(rows_fail) > 0 and rows_fail[0] < img.shape[0] * 0.2  # the verdict block is at the top
    magenta = np.all(np.abs(img - np.array(MAGENTA)) < 0.08, axis=2)
    assert magenta.sum() > 5000  # the figure is drawn
    assert np.nonzero(magenta.any(axis=1))[0][0] > rows_fail[0]  # below the verdict
