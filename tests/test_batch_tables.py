"""Table II / Table III from synthetic per-run metrics: statistics, signs, n/a reasons, renderers."""

from __future__ import annotations

import csv
import io
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.batch.report import aggregate, write_tables
from dsec_replay.batch.runner import RunResult
from dsec_replay.metrics.tables import Cell, improvement
from dsec_replay.render import tables as render_tables


def _run(name: str, scenario: str | None, controller: str, sources: dict[str, dict[str, Any]],
         **info: Any) -> RunResult:  # fmt: skip
    run_info = {"controller": controller, **info}
    if scenario is not None:
        run_info["scenario"] = scenario
    return RunResult(Path(f"{name}.bag"), name, "0" * 64, False, {"run_info": run_info, "sources": sources})


def _collision(f: float, di: float, f_t: float = 280.0) -> dict[str, Any]:
    return {"peak_impact_force_n": f, "peak_danger_index": di, "danger_index_at_impact": di / 2,
            "worst_contact": {"body_region": "hand", "limits": {"f_t_n": f_t}}}  # fmt: skip


# recorded under BEC: 3 trials, under DSEC: 3 trials; every run replayed under fi/bec/dsec
REC_BEC = [40.0, 60.0, 50.0]
REC_DSEC = [30.0, 35.0, 28.0]
RE_FI = [110.0, 120.0, 100.0, 90.0, 105.0, 115.0]
RE_BEC = [45.0, 55.0, 52.0, 47.0, 50.0, 49.0]
RE_DSEC = [33.0, 31.0, 29.0, 36.0, 30.0, 32.0]
DI = [1.0, 2.0, 1.5, 0.8, 0.9, 0.7]
GUIDE = {  # controller -> [(completion s, sparc, ldlj, controllable N)] per trial
    "bec": [(14.0, -2.0, -23.0, 12.0), (12.0, -1.8, -21.0, 10.0)],
    "dsec": [(10.0, -1.7, -20.0, 15.0), (11.0, -1.6, -19.0, 17.0)],
}


def _runs() -> list[RunResult]:
    runs = []
    for i in range(6):
        ctrl = "bec" if i < 3 else "dsec"
        rec = (REC_BEC + REC_DSEC)[i]
        runs.append(_run(f"ee_{ctrl}_{i}", "ee_hand", ctrl, {
            "recorded": _collision(rec, DI[i]), "fi": _collision(RE_FI[i], 9.0), "bec": _collision(RE_BEC[i], 3.0),
            "dsec": _collision(RE_DSEC[i], 2.0)}))  # fmt: skip
    for ctrl, trials in GUIDE.items():
        for j, (t, s, ld, fc) in enumerate(trials):
            block = {"completion_time_s": t, "sparc": s, "ldlj": ld, "controllable_force_n": fc,
                     "peak_impact_force_n": 25.0}  # the operator's push: never in Table II
            runs.append(_run(f"g_{ctrl}_{j}", "wall_slide", ctrl, {"recorded": block}))
    return runs


def _ms(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs)
    return float(a.mean()), float(a.std(ddof=1))


def test_table2_equals_independent_computation() -> None:
    t = aggregate(_runs()).tables
    assert t.keys2 == ["scenario"] and {r.group["scenario"] for r in t.table2} == {"ee_hand"}  # no guidance row
    rec = next(r for r in t.table2 if r.basis == "recorded")
    rep = next(r for r in t.table2 if r.basis == "replayed")
    for got, want in ((rec.cells["bec"], REC_BEC), (rec.cells["dsec"], REC_DSEC), (rep.cells["fi"], RE_FI),
                      (rep.cells["bec"], RE_BEC), (rep.cells["dsec"], RE_DSEC)):  # fmt: skip
        mean, std = _ms(want)
        assert got.n == len(want) and got.mean == pytest.approx(mean, rel=1e-12) and got.std == pytest.approx(std, rel=1e-12)
    assert rec.cells["fi"].mean is None and rec.cells["fi"].note == "no run recorded under FI"
    # lower is better: 100 (base - dsec) / |base| of the means
    assert rec.vs_bec.pct == pytest.approx(100 * (np.mean(REC_BEC) - np.mean(REC_DSEC)) / np.mean(REC_BEC))
    assert rep.vs_fi.pct == pytest.approx(100 * (np.mean(RE_FI) - np.mean(RE_DSEC)) / np.mean(RE_FI))
    assert rep.vs_bec.pct is not None and rep.vs_bec.pct > 0
    assert rec.vs_fi.pct is None and rec.vs_fi.note == "no FI value"
    assert [(x.region, x.f_t_n) for x in rec.limits] == [("hand", 280.0)]


def test_table3_signs_per_metric_by_hand() -> None:
    t = aggregate(_runs()).tables
    rows = {(r.task, r.metric, r.basis): r for r in t.table3}
    assert {k[0] for k in rows} == {"collision", "guidance"}
    assert not any(k[2] == "replayed" for k in rows if k[0] == "guidance")  # no counterfactual there
    cols = dict(zip(("completion_time_s", "sparc", "ldlj", "controllable_force_n"), range(4), strict=True))
    for metric, j in cols.items():
        b = [tr[j] for tr in GUIDE["bec"]]
        d = [tr[j] for tr in GUIDE["dsec"]]
        r = rows[("guidance", metric, "recorded")]
        assert (r.bec.mean, r.dsec.mean) == (pytest.approx(np.mean(b)), pytest.approx(np.mean(d)))
        assert r.bec.std == pytest.approx(np.std(b, ddof=1))
        mb, md = np.mean(b), np.mean(d)
        # by hand: completion time lower is better; SPARC, LDLJ (closer to 0) and controllable force higher
        want = 100 * (mb - md) / abs(mb) if metric == "completion_time_s" else 100 * (md - mb) / abs(mb)
        assert r.change.pct == pytest.approx(want)
        assert r.change.pct > 0  # DSEC-Aware better on every guidance metric of these numbers
    di = rows[("collision", "peak_danger_index", "recorded")]
    assert di.bec.mean == pytest.approx(np.mean(DI[:3])) and di.bec.note is None  # peak_danger_index read
    assert rows[("collision", "peak_danger_index", "replayed")].dsec.mean == pytest.approx(2.0)


def test_na_reasons() -> None:
    runs = [
        _run("a", "ee_hand", "bec", {"recorded": {"peak_impact_force_n": 40.0, "danger_index_at_impact": 0.4}}),
        _run("b", "ee_hand", "dsec", {"recorded": {"peak_impact_force_n": None, "danger_index_at_impact": 0.3}}),
        _run("c", "guidance", "bec", {"recorded": {"controllable_force_n": 0.01, "completion_time_s": None}}),
        _run("d", "guidance", "dsec", {"recorded": {"controllable_force_n": 1.57, "completion_time_s": 9.0}}),
        _run("e", None, "bec", {"recorded": {"controllable_force_n": 5.0, "peak_impact_force_n": 5.0, "sparc": -2.0}}),
    ]
    t = aggregate(runs).tables
    rows = {(r.task, r.metric): r for r in t.table3}
    r = rows[("collision", "peak_impact_force_n")]
    assert r.dsec.mean is None and r.dsec.note == "no value: sources.recorded.peak_impact_force_n is null in the 1 run(s) recorded under DSEC-Aware"
    assert r.change.pct is None and r.change.note == "no DSEC-Aware value"
    assert r.bec.n == 1 and r.bec.std is None  # one trial: std n/a, never 0
    di = rows[("collision", "peak_danger_index")]
    assert di.bec.mean == 0.4 and "Danger Index at impact (J) used: no peak_danger_index in 1 of 1" in (di.bec.note or "")
    # a near-zero baseline gives no percentage (the issue's -15650 %)
    cf = rows[("guidance", "controllable_force_n")]
    assert cf.change.pct is None and cf.change.note is not None and cf.change.note.startswith("baseline too small")
    assert rows[("guidance", "completion_time_s")].bec.note == "no value: sources.recorded.completion_time_s is null in the 1 run(s) recorded under BEC"
    # unknown task (no scenario): both tables, n/a where the metric is task-specific
    unknown = rows[("unknown", "controllable_force_n")]
    assert unknown.bec.mean is None and (unknown.bec.note or "").startswith("not applicable")
    assert rows[("unknown", "sparc")].bec.mean == -2.0
    t2 = {(r.group["scenario"], r.basis): r for r in t.table2}
    assert set(t2) == {("ee_hand", "recorded"), ("n/a", "recorded")}
    assert (t2[("n/a", "recorded")].cells["bec"].note or "").startswith("not applicable")
    # the floors: absolute per unit and relative to the larger magnitude
    assert improvement("peak_impact_force_n", Cell(1, 0.4, None, 1), Cell(1, 10.0, None, 1), "bec").pct is None
    assert improvement("peak_impact_force_n", Cell(1, 0.6, None, 1), Cell(1, 0.3, None, 1), "bec").pct == pytest.approx(50.0)
    assert improvement("peak_impact_force_n", Cell(1, 2.0, None, 1), Cell(1, 300.0, None, 1), "bec").pct is None
    # task override by tag
    tagged = aggregate(runs, tags={"task": "collision"}).tables
    assert {r.task for r in tagged.table3} == {"collision"}


def test_outputs_share_labels_and_escape(tmp_path: Path) -> None:
    evil = "<img src=x onerror=alert(1)>"
    rep = aggregate(_runs(), tags={"site": evil})
    write_tables(rep, tmp_path)
    page = (tmp_path / "report.html").read_text()
    assert evil not in page and "&lt;img src=x onerror=alert(1)&gt;" in page
    assert page.count("<style>") == 1 and "dsec-replay" in page and 'src="data:image/png;base64,' in page
    md = (tmp_path / "table.md").read_text()
    assert evil not in md and r"\<img src=x onerror=alert(1)\>" in md
    tex = (tmp_path / "table.tex").read_text()
    for text in (md, page, tex):
        for label in ("FI", "BEC", "DSEC-Aware", "Recorded", "Replayed", "Peak impact force (N)", "Completion time (s)",
                      "Smoothness SPARC", "Controllable force (N)", "Peak Danger Index (J)"):  # fmt: skip
            assert label in text, label
        assert "fi/bec/dsec" not in text
    for name in ("table2.csv", "table3.csv"):
        header = next(csv.reader(io.StringIO((tmp_path / name).read_text())))
        assert any("DSEC-Aware" in h for h in header) and "BEC mean" in " ".join(header)
    doc = json.loads((tmp_path / "table.json").read_text())
    row = doc["table3"]["rows"][0]
    assert set(row["metric"]) >= {"key", "label", "unit"} and row["bec"]["label"] == "BEC"
    assert doc["table2"]["metric"] == {"key": "peak_impact_force_n", "label": "Peak impact force", "unit": "N",
                                       "header": "Peak impact force (N)", "better": "lower"}  # fmt: skip
    assert "NaN" not in (tmp_path / "table.json").read_text()
    assert (tmp_path / "fig_peak_force.png").read_bytes().startswith(b"\x89PNG")
    assert "-15650" not in md


PDFLATEX = shutil.which("pdflatex")


@pytest.mark.skipif(PDFLATEX is None, reason="pdflatex absent (Debian texlive-latex-recommended; .ci/run installs it)")
def test_latex_compiles_with_booktabs(tmp_path: Path) -> None:
    assert PDFLATEX is not None
    rep = aggregate(_runs(), tags={"site": "lab_1 & 50% #2 {x}"})
    write_tables(rep, tmp_path)
    tex = (tmp_path / "table.tex").read_text()
    assert tex.index("\\toprule") < tex.index("\\midrule") < tex.index("\\bottomrule")
    (tmp_path / "doc.tex").write_text("\\documentclass{article}\n\\usepackage{booktabs}\n\\begin{document}\n"
                                      "\\input{table.tex}\n\\end{document}\n")  # fmt: skip
    proc = subprocess.run([PDFLATEX, "-interaction=nonstopmode", "-halt-on-error", "doc.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert (tmp_path / "doc.pdf").stat().st_size > 1000


def test_fmt() -> None:
    assert render_tables.fmt_pct(None) == "n/a" and render_tables.fmt_pct(12.345) == "+12.3 %"
    assert render_tables.fmt_number(123.45) == "123.5" and render_tables.fmt_number(0.01234) == "0.0123"
