"""The per-run figures (render/figures.py): written, limits drawn at the ISO values, captions that say so."""

from __future__ import annotations

import dataclasses
import itertools
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from dsec_replay.analysis import Analysis, AnalyzeOptions, analyze_recording
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.render import figures as F

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
NAMES = ["force.png", "energy.png", "ee_path.png", "internal_states.png"]


@pytest.fixture(scope="module")
def analysis() -> Analysis:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    return analyze_recording(FIXTURE, AnalyzeOptions(rerun=False, sensitivity=False))


def _hlines(ax: Any) -> set[float]:
    """y of every horizontal line spanning the axes (axhline: x in axes coordinates 0..1)."""
    out = set()
    for ln in ax.get_lines():
        x, y = np.asarray(ln.get_xdata(), dtype=float), np.asarray(ln.get_ydata(), dtype=float)
        if len(y) == 2 and y[0] == y[1] and list(x) == [0.0, 1.0]:
            out.add(round(float(y[0]), 6))
    return out


def _vlines(ax: Any) -> set[float]:
    out = set()
    for ln in ax.get_lines():
        x, y = np.asarray(ln.get_xdata(), dtype=float), np.asarray(ln.get_ydata(), dtype=float)
        if len(x) == 2 and x[0] == x[1] and list(y) == [0.0, 1.0]:
            out.add(round(float(x[0]), 6))
    return out


def _close(fig: Any) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _legend_clear_of_data(fig: Any, ax: Any) -> None:
    """The legend's box does not overlap the axes' data area (it sits outside)."""
    fig.canvas.draw()
    leg = ax.get_legend()
    assert leg is not None
    lb, ab = leg.get_window_extent(), ax.get_window_extent()
    inter_w = min(lb.x1, ab.x1) - max(lb.x0, ab.x0)
    inter_h = min(lb.y1, ab.y1) - max(lb.y0, ab.y0)
    assert inter_w <= 1.0 or inter_h <= 1.0, (lb, ab)


def test_every_figure_written_non_empty(analysis: Analysis, tmp_path: Path) -> None:
    # (how fast they are drawn is benchmarked, not asserted: docs/performance.md)
    written = F.figures(analysis, tmp_path)
    assert [f.name for f in written] == NAMES
    for f in written:
        data = (tmp_path / f.name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and 10_000 < len(data) < 1_000_000, f.name
        assert f.title and f.caption.count(". ") + 1 <= 4 and "Read:" in f.caption, f


def test_force_figure_draws_the_hand_limits_from_the_iso_table(analysis: Analysis) -> None:
    hand = load_body_model().region("hand")
    f_qs = hand.f_qs_n
    assert f_qs == 140.0  # ISO/TS 15066 Table A.2, hands and fingers
    f_t = 2.0 * f_qs  # transient = 2 x quasi-static (ISO/TS 15066 A.3.2)
    fig, meta = F.force_figure(analysis)
    ax = fig.axes[0]
    assert {f_qs, f_t} <= _hlines(ax)
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert any("F_QS hand 140 N" in s for s in labels) and any("F_T hand 280 N" in s for s in labels)
    assert "hand" in meta.caption and "140 N" in meta.caption and "280 N" in meta.caption
    assert ax.get_xlabel().endswith("(s)") and ax.get_ylabel().endswith("(N)")
    # the BEC replay ran past the end of the recording: marked and said
    end = analysis.metrics["input"]["duration_s"]
    until = analysis.metrics["sources"]["bec"]["simulated_until_s"]
    assert until > end + 0.1
    assert round(end, 6) in _vlines(ax)
    assert f"ends at {end:.2f} s" in meta.caption and f"BEC to {until:.2f} s" in meta.caption
    # contact windows shaded: one span per contact row of every source
    n_rows = sum(len(s["contacts"]) for s in analysis.metrics["sources"].values())
    assert len(ax.patches) == n_rows
    _legend_clear_of_data(fig, ax)
    _close(fig)


def test_energy_figure_draws_the_region_energy_limit(analysis: Analysis) -> None:
    hand = load_body_model().region("hand")
    assert hand.energy_limit_j() == pytest.approx(0.49)  # ISO/TS 15066 Table A.4, hand
    fig, meta = F.energy_figure(analysis)
    ax = fig.axes[0]
    assert 0.49 in _hlines(ax)
    assert "hand 0.49 J" in meta.caption and ax.get_yscale() == "log"
    _legend_clear_of_data(fig, ax)
    _close(fig)


def test_ee_path_marks_start_end_base_and_the_worst_contact(analysis: Analysis) -> None:
    fig, meta = F.ee_path_figure(analysis)
    ax = fig.axes[0]
    markers = [ln.get_marker() for ln in ax.get_lines()]
    n_sources = analysis.robot["source"].nunique()
    assert markers.count("o") == n_sources and markers.count("s") == n_sources and "*" in markers
    # the base footprint (the 0.96 m x 0.793 m bumper box) at the start: a closed 5-point outline
    outlines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 5]
    assert len(outlines) == 1 + n_sources
    xy = np.c_[outlines[0].get_xdata(), outlines[0].get_ydata()]
    sides = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert sorted(np.round(sides, 3)) == pytest.approx([0.793, 0.793, 0.96, 0.96], abs=1e-3)
    assert "footprint" in meta.caption and "ee_sphere~right_hand" in meta.caption
    assert ax.get_xlabel().startswith("x (m") and ax.get_ylabel().startswith("y (m")
    _close(fig)


def test_internal_states_is_the_fig10_layout(analysis: Analysis) -> None:
    source, pair = F.plotted_pair(analysis)
    assert source == "dsec" and pair == analysis.metrics["sources"]["dsec"]["binding_pair"]
    fig, meta = F.internal_states_figure(analysis)
    main = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(main) == 3 and len(fig.axes) == 6  # three panels, each with a twin axis
    assert pair in meta.title and pair in meta.caption and "N s/m" in meta.caption
    region = load_body_model().region(analysis.pairs.loc[analysis.pairs["pair"] == pair, "body_region"].iloc[0])
    assert {region.f_qs_n, 2.0 * region.f_qs_n} <= _hlines(main[2])
    for ax in main:
        assert len(ax.get_legend().get_texts()) <= 4
        _legend_clear_of_data(fig, ax)
    twins = [ax for ax in fig.axes if ax not in main]
    assert "N s/m" in twins[1].get_ylabel() and "(J)" in twins[2].get_ylabel()
    _close(fig)


def test_figures_without_contacts_or_replays(analysis: Analysis, tmp_path: Path) -> None:
    metrics = dict(analysis.metrics)
    rec = dict(metrics["sources"]["recorded"], contacts=[], worst_contact=None)
    metrics["sources"] = {"recorded": rec}
    only = dataclasses.replace(
        analysis, metrics=metrics, pair_tables={"recorded": analysis.pair_tables["recorded"]},
        robot=analysis.robot[analysis.robot["source"] == "recorded"],
    )  # fmt: skip
    written = F.figures(only, tmp_path)
    assert [f.name for f in written] == NAMES
    assert "no source touched" in written[0].caption.lower()
    assert "end of recording" not in written[0].caption


def test_decimation_keeps_the_peaks() -> None:
    t = np.linspace(0.0, 10.0, 100_001)
    y = np.sin(t)
    y[54_321] = 50.0
    y[12_345] = -40.0
    td, yd = F.decimate(t, y)
    assert len(td) <= F.MAX_POINTS + 1 and yd.max() == 50.0 and yd.min() == -40.0
    assert td[0] == t[0] and td[-1] == t[-1] and np.all(np.diff(td) > 0)


def test_quickstart_has_one_row_per_contact(analysis: Analysis) -> None:
    """Each FI impact is one row; its bounces are the spells of the simulated force."""
    fi = analysis.metrics["sources"]["fi"]["contacts"]
    force = analysis.robot.loc[analysis.robot["source"] == "fi", "contact_force_n"].to_numpy() > 0.0
    spells = int(np.sum(force & ~np.r_[False, force[:-1]]))
    assert len(fi) == 1 and fi[0]["bounces"] == spells == 4
    for source, s in analysis.metrics["sources"].items():
        rows = s["contacts"]
        for a, b in itertools.pairwise(rows):
            assert a["body_part"] != b["body_part"] or b["start_s"] - a["end_s"] >= 0.1, source


def test_decimation_keeps_the_same_samples_as_a_loop() -> None:
    """The vectorized decimation keeps, per bucket, the first, the first minimum and the first
    maximum sample: the indices of a plain loop over the buckets (the former implementation)."""
    rng = np.random.default_rng(3)
    for n in (F.MAX_POINTS + 1, 10_007, 250_000):
        t = np.arange(n, dtype=float)
        y = np.round(rng.normal(size=n), 1)  # ties: the first of equal values must be kept
        y[rng.random(n) < 0.05] = np.nan
        edges = np.linspace(0, n, F.MAX_POINTS // 3 + 1).astype(int)
        yy = np.nan_to_num(y, nan=0.0)
        keep = [k for a, b in itertools.pairwise(edges.tolist()) if b > a
                for k in (a, a + int(np.argmin(yy[a:b])), a + int(np.argmax(yy[a:b])))]  # fmt: skip
        idx = np.unique(np.r_[keep, n - 1])
        td, yd = F.decimate(t, y)
        assert np.array_equal(td, t[idx]) and np.array_equal(yd, y[idx], equal_nan=True)


def test_drawn_peaks_are_the_data_peaks(analysis: Analysis) -> None:
    """Decimated lines keep every source's peak force and the plotted pair's peaks exactly."""
    fig, _ = F.force_figure(analysis)
    lines = {ln.get_label(): np.asarray(ln.get_ydata(), dtype=float) for ln in fig.axes[0].get_lines()}
    for source, grp in analysis.robot.groupby("source", sort=False):
        drawn = lines[F._label(str(source))]
        assert np.nanmax(drawn) == np.nanmax(grp["contact_force_n"].to_numpy(dtype=float)), source
    _close(fig)
    # a long run (decimated: 40 x the recorded rows) with a one-sample spike and dip
    rec = analysis.robot[analysis.robot["source"] == "recorded"]
    long = pd.concat([rec] * 40, ignore_index=True)
    long["time_ns"] = int(rec["time_ns"].iloc[0]) + np.arange(len(long), dtype=np.int64) * 2_000_000
    force = long["contact_force_n"].to_numpy(dtype=float).copy()
    force[12_345], force[23_456] = 321.5, -7.25
    long["contact_force_n"] = force
    fig, _ = F.force_figure(dataclasses.replace(analysis, robot=long))
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == F._label("recorded")]
    drawn = np.asarray(line.get_ydata(), dtype=float)
    assert len(drawn) <= F.MAX_POINTS + 1 < len(long)
    assert np.nanmax(drawn) == 321.5 and np.nanmin(drawn) == -7.25
    _close(fig)
    source, pair = F.plotted_pair(analysis)
    rows = analysis.pairs[(analysis.pairs["source"] == source) & (analysis.pairs["pair"] == pair)]
    fig, _ = F.internal_states_figure(analysis)
    panels = {str(ln.get_label()): np.asarray(ln.get_ydata(), dtype=float) for ax in fig.axes for ln in ax.get_lines()}
    for label, col in (("E_j (J)", "energy_j"), ("F_imp predicted (N)", "f_imp_n"), ("Danger Index f_D (J)", "danger_index_j")):
        data = rows[col].to_numpy(dtype=float)
        assert np.nanmax(panels[label]) == np.nanmax(data) and np.nanmin(panels[label]) == np.nanmin(data), label
    _close(fig)


def test_figure_data_is_small_and_draws_the_same(analysis: Analysis, tmp_path: Path) -> None:
    """What crosses to the figure worker is a few series, and it draws the very same files."""
    import pickle

    from dsec_replay.render.figure_data import figure_data

    data = figure_data(analysis)
    assert len(pickle.dumps(data)) * 5 < len(pickle.dumps(analysis.pairs))
    a, b = F.figures(analysis, tmp_path / "a"), F.figures(pickle.loads(pickle.dumps(data)), tmp_path / "b")
    assert a == b
    for f in a:
        assert (tmp_path / "a" / f.name).read_bytes() == (tmp_path / "b" / f.name).read_bytes(), f.name


def test_figure_worker_writes_the_same_files(analysis: Analysis, tmp_path: Path) -> None:
    from dsec_replay.render.figure_data import figure_data
    from dsec_replay.render.figure_worker import FigureWorker

    inline = F.figures(analysis, tmp_path / "inline")
    with FigureWorker() as worker:
        drawn = worker.draw(figure_data(analysis), tmp_path / "worker").result(timeout=300)
    assert drawn == [(f.name, f.title, f.caption) for f in inline]
    for f in inline:
        assert (tmp_path / "inline" / f.name).read_bytes() == (tmp_path / "worker" / f.name).read_bytes(), f.name


def test_ee_path_is_the_analysis_own(analysis: Analysis) -> None:
    """The path figure draws the positions the analysis computed (the renderer computes none)."""
    from dsec_replay.render.figure_data import ee_path

    link = "ee_link"
    assert set(analysis.ee_path_m) == set(analysis.robot["source"].unique())
    recomputed = ee_path(dataclasses.replace(analysis, ee_path_m={}), link)
    for source, xyz in analysis.ee_path_m.items():
        assert np.array_equal(xyz, recomputed[source]), source


def test_one_draw_writes_the_bytes_savefig_writes(analysis: Analysis, tmp_path: Path) -> None:
    """``save_png`` (one draw) writes the PNG ``savefig`` writes (two draws), byte for byte, for
    every figure: the constrained layout is the same after one draw."""
    import matplotlib

    matplotlib.use("Agg")
    for draw in (F.force_figure, F.energy_figure, F.ee_path_figure, F.internal_states_figure):
        fig, meta = draw(analysis)
        fig.savefig(tmp_path / f"savefig_{meta.name}", dpi=F.DPI)
        _close(fig)
        fig, meta = draw(analysis)
        F.save_png(fig, tmp_path / meta.name, F.DPI)
        _close(fig)
        assert (tmp_path / meta.name).read_bytes() == (tmp_path / f"savefig_{meta.name}").read_bytes(), meta.name


def _drawn_in(pids: Path, draw: Any) -> Any:
    """``draw``, which notes the process that ran it in the file ``pids``."""

    def noted(data: Any) -> Any:
        with pids.open("a") as fh:
            fh.write(f"{os.getpid()}\n")
        return draw(data)

    return noted


def test_parallel_figures_are_the_same_files_with_one_drawn_in_a_child(
    analysis: Analysis, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``parallel``: the internal-states figure is drawn in a forked child while the others are
    drawn here; the figures, their order and their bytes are those of the serial drawing."""
    serial = F.figures(analysis, tmp_path / "serial")
    pids = tmp_path / "pids.txt"
    monkeypatch.setattr(F, "internal_states_figure", _drawn_in(pids, F.internal_states_figure))
    parallel = F.figures(analysis, tmp_path / "parallel", parallel=True)
    assert parallel == serial
    assert [f.name for f in parallel][-1] == "internal_states.png"
    (drawer,) = {int(x) for x in pids.read_text().split()}
    assert drawer != os.getpid()
    for f in serial:
        assert (tmp_path / "serial" / f.name).read_bytes() == (tmp_path / "parallel" / f.name).read_bytes(), f.name


def test_parallel_figure_whose_child_fails_is_drawn_here(
    analysis: Analysis, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A child that fails (here: its drawing raises) leaves the figure to this process: the same file."""
    serial = F.figures(analysis, tmp_path / "serial")
    here = os.getpid()
    draw = F.internal_states_figure

    def fails_in_a_child(data: Any) -> Any:
        if os.getpid() != here:
            raise RuntimeError("killed mid-drawing")
        return draw(data)

    monkeypatch.setattr(F, "internal_states_figure", fails_in_a_child)
    assert F.figures(analysis, tmp_path / "parallel", parallel=True) == serial
    name = "internal_states.png"
    assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "parallel" / name).read_bytes()


def test_figure_worker_dies_with_its_parent(tmp_path: Path) -> None:
    """The worker (and so its twin) is killed when the command's process dies abruptly (no
    worker drawing on for nobody): PR_SET_PDEATHSIG, as every other helper of ``analyze``."""
    import subprocess
    import sys

    code = ("import os, sys\nfrom dsec_replay.render.figure_worker import FigureWorker\n"
            "w = FigureWorker()\nw._pool.submit(int).result()\n"
            "print(*w._pool._processes, flush=True)\nos._exit(0)\n")  # fmt: skip
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120,
                         env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})  # fmt: skip
    (pid,) = (int(x) for x in out.stdout.split())
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        with open(f"/proc/{pid}/stat") as fh:  # a zombie waiting for its reaper is dead too
            if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                return
        time.sleep(0.05)
    raise AssertionError(f"figure worker {pid} outlived its parent")
