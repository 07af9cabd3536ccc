"""The per-run figures of ``analyze``: each carries the limit it is judged against.

Renderers draw what the metrics computed: the contacts, their body regions and ISO/TS 15066
limits come from ``analysis.metrics["sources"][s]["contacts"]``, the time series from
``analysis.pair_tables`` / ``analysis.robot``. The four figures follow the paper's layouts:

* ``force.png`` (Fig. 6 a-c): contact force per source with F_QS / F_T of the worst contact's
  region, contact windows shaded, the end of the recording marked where a replay ran past it;
* ``energy.png``: E_j and Ē_j of the worst contact's pair per source with the region's energy limit;
* ``ee_path.png`` (Fig. 9): the end-effector path in the plane, start/end, the base footprint,
  the body parts' tracks and the worst contact's point;
* ``internal_states.png`` (Fig. 10 a-c): DSEC-Aware's energies and powers, speeds and damping,
  predicted impact force and Danger Index, for the pair it held at its bound.

Each figure comes back as a :class:`Figure` (file name, title and a caption that says what to read).
Long series are decimated to about :data:`MAX_POINTS` points per line, keeping each bucket's minimum
and maximum so that peaks survive.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.metrics.names import DAMPING_UNIT, source_label
from dsec_replay.overlap import Forked
from dsec_replay.render.figure_data import FigureData, figure_data

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

    from dsec_replay.analysis import Analysis

COLORS = {"recorded": "C0", "fi": "C1", "bec": "C2", "dsec": "C3"}
DPI = 100
MAX_POINTS = 2000
#: Legend outside the axes, to their right: it never covers the data.
OUTSIDE: dict[str, Any] = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0, "fontsize": 8}


@dataclass(frozen=True)
class Figure:
    """One written figure: ``name`` (png file name), ``title`` and ``caption`` (what to read from it)."""

    name: str
    title: str
    caption: str


def figures(analysis: Analysis | FigureData, out: Path, *, parallel: bool = False) -> list[Figure]:
    """Draw every figure into the folder ``out``; returns them in display order.

    ``parallel``: draw the internal-states figure (six axes: about half of the four figures'
    drawing time) in a forked child while this process draws the other three
    (:class:`dsec_replay.overlap.Forked`; where no child can run, or it fails, it is drawn here
    after them). The files are the same either way (tests/test_figures.py)."""
    import matplotlib

    matplotlib.use("Agg")

    data = figure_data(analysis)
    out.mkdir(parents=True, exist_ok=True)
    side = Forked(partial(_draw_one, internal_states_figure, data, out), enabled=parallel)
    try:
        written = [_draw_one(draw, data, out) for draw in (force_figure, energy_figure, ee_path_figure)]
        written.append(side.result())
    except BaseException:
        side.cancel()  # before the caller removes the folder it draws into
        raise
    return written


def _draw_one(draw: Callable[[FigureData], tuple[MplFigure, Figure]], data: FigureData, out: Path) -> Figure:
    """Draw one figure of ``data`` into ``out`` (its PNG written, the figure closed)."""
    import matplotlib.pyplot as plt

    fig, meta = draw(data)
    try:
        save_png(fig, out / meta.name, DPI)
    finally:
        plt.close(fig)
    return meta


def save_png(fig: MplFigure, path: Path, dpi: float) -> None:
    """``fig.savefig(path, dpi=dpi)`` (PNG, Agg) in one draw instead of two: with a layout engine
    ``savefig`` draws the figure once without rendering, then again; the constrained layout is
    computed in the draw either way, so one draw renders the same pixels (tested against
    ``savefig``, byte for byte: tests/test_figures.py), for 25-30 % less time (docs/performance.md).
    The PNG is written as ``savefig`` writes it (``imsave`` of the canvas with its metadata)."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.image import imsave

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    metadata = {"Software": f"Matplotlib version{mpl.__version__}, https://matplotlib.org/"}
    imsave(path, canvas.buffer_rgba(), format="png", origin="upper", dpi=dpi, metadata=metadata)


# --------------------------------------------------------------------------- helpers


def _label(source: str) -> str:
    return source_label(source) + ("" if source == "recorded" else " (replay)")


def _seconds(analysis: FigureData, time_ns: Any) -> NDArray[np.float64]:
    t0 = int(analysis.metrics["input"]["start_ns"])
    return np.asarray((np.asarray(time_ns, dtype=np.int64) - t0) * 1e-9, dtype=np.float64)


def decimate(t: NDArray[np.float64], y: NDArray[np.float64], max_points: int = MAX_POINTS) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """At most ~``max_points`` samples of (t, y): per bucket its first, minimum and maximum sample.

    ``max_points // 3`` equal buckets of samples (about one per pixel column of a figure's axes),
    so every peak and trough is drawn at its exact value. Vectorized (one stable sort per
    extreme: the first minimum and the first maximum of each bucket, as ``argmin``/``argmax``).
    """
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max(max_points // 3, 1)
    edges = np.unique(np.linspace(0, n, buckets + 1).astype(int))
    starts = edges[:-1]
    bucket = np.searchsorted(edges, np.arange(n), side="right") - 1
    yy = np.nan_to_num(np.asarray(y, dtype=float), nan=0.0)
    first_min = np.lexsort((yy, bucket))[starts]  # sorted by bucket, then value: each bucket's first row
    first_max = np.lexsort((-yy, bucket))[starts]
    idx = np.unique(np.r_[starts, first_min, first_max, n - 1])
    return t[idx], y[idx]


def _plot(ax: Axes, t: Any, y: Any, **kw: Any) -> Any:
    tt, yy = decimate(np.asarray(t, dtype=float), np.asarray(y, dtype=float))
    return ax.plot(tt, yy, **kw)[0]


def _contacts(analysis: FigureData, source: str) -> list[dict[str, Any]]:
    return list(analysis.metrics["sources"].get(source, {}).get("contacts") or [])


def _shade(ax: Axes, analysis: FigureData, sources: list[str] | None = None) -> None:
    """Contact windows of each source, shaded in its colour."""
    for source in sources or list(analysis.metrics["sources"]):
        for c in _contacts(analysis, source):
            ax.axvspan(c["start_s"], max(c["end_s"], c["start_s"] + 0.004), color=COLORS.get(source, "gray"), alpha=0.1, lw=0)


def worst_overall(analysis: Analysis | FigureData) -> tuple[str, dict[str, Any]] | None:
    """(source, contact) of the contact with the largest peak force against its F_T over every source."""
    best: tuple[str, dict[str, Any]] | None = None
    for source, s in analysis.metrics["sources"].items():
        w = s.get("worst_contact")
        if w and (best is None or w["peak_over_f_t"] > best[1]["peak_over_f_t"]):
            best = (source, w)
    return best


def region_limits(analysis: Analysis | FigureData, region: str) -> dict[str, Any]:
    """The ISO/TS 15066 limits of ``region``: those a contact carries, else the run's body model's."""
    for s in analysis.metrics["sources"].values():
        for c in s.get("contacts") or []:
            if c["body_region"] == region:
                return dict(c["limits"])
    from dsec_replay.physics.body_model import load_body_model

    r = load_body_model(analysis.metrics.get("body_model", {}).get("profile", "iso15066")).region(region)
    return {"f_qs_n": r.f_qs_n, "f_t_n": r.transient_force_limit_n(), "energy_limit_j": r.energy_limit_j(),
            "energy_limit_source": r.energy_limit_source(), "transient_permissible": r.transient_applicable}  # fmt: skip


def _force_lines(ax: Axes, lim: dict[str, Any], region: str) -> None:
    ax.axhline(lim["f_qs_n"], color="k", ls="--", lw=1.0, label=f"F_QS {region} {lim['f_qs_n']:.0f} N (quasi-static)")
    if lim.get("transient_permissible", True):
        ax.axhline(lim["f_t_n"], color="k", ls=":", lw=1.2, label=f"F_T {region} {lim['f_t_n']:.0f} N (transient)")


def _pair_rows(analysis: FigureData, source: str, pair: str) -> pd.DataFrame:
    return analysis.rows(source, pair)


def _overrun(analysis: FigureData) -> dict[str, float]:
    """Replays that ran past the end of the recording: source -> simulated until (s)."""
    end = float(analysis.metrics["input"]["duration_s"])
    out: dict[str, float] = {}
    for source, s in analysis.metrics["sources"].items():
        until = s.get("simulated_until_s")
        if until is not None and until > end + float(s.get("sample_period_s") or 0.0) + 1e-9:
            out[source] = float(until)
    return out


# --------------------------------------------------------------------------- Fig. 6: force


def force_figure(analysis: Analysis | FigureData) -> tuple[MplFigure, Figure]:
    """Fig. 6(a-c): contact force per source against F_QS / F_T of the worst contact's region."""
    import matplotlib.pyplot as plt

    analysis = figure_data(analysis)

    fig, ax = plt.subplots(figsize=(9.5, 4.5), layout="constrained")
    for source, grp in analysis.robot.groupby("source", sort=False):
        _plot(ax, _seconds(analysis, grp["time_ns"]), grp["contact_force_n"], color=COLORS.get(str(source)),
              lw=1.1, label=_label(str(source)))  # fmt: skip
    _shade(ax, analysis)
    worst = worst_overall(analysis)
    region = worst[1]["body_region"] if worst else None
    if region:
        _force_lines(ax, region_limits(analysis, region), region)
    end = float(analysis.metrics["input"]["duration_s"])
    over = _overrun(analysis)
    if over:
        ax.axvline(end, color="gray", lw=1.0, ls="-.", label=f"end of recording ({end:.2f} s)")
    ax.set_xlabel("time since the start of the recording (s)")
    ax.set_ylabel("contact force |F| (N)")
    title = "Contact force per source (recorded: wrist sensor; replays: simulated)"
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(**OUTSIDE)
    if region:
        lim = region_limits(analysis, region)
        t_part = f" dotted F_T {lim['f_t_n']:.0f} N" if lim.get("transient_permissible", True) else " no F_T (transient contact not permissible)"
        caption = (f"Contact force per source against the ISO/TS 15066 limits of the {region} (the worst contact's region: "
                   f"dashed F_QS {lim['f_qs_n']:.0f} N,{t_part}); shaded: contact windows. Read: which controller "
                   "keeps the impact peak below F_T and the push after it below F_QS.")  # fmt: skip
    else:
        caption = "Contact force per source; no source touched the human, so no limit applies."
    if over:
        runs = ", ".join(f"{source_label(s)} to {t:.2f} s" for s, t in over.items())
        caption += f" The recording ends at {end:.2f} s (dash-dot); the replays continued past it: {runs}."
    return fig, Figure("force.png", title, caption)


# --------------------------------------------------------------------------- energy


def energy_figure(analysis: Analysis | FigureData) -> tuple[MplFigure, Figure]:
    """E_j and Ē_j of each source's worst-contact pair, with the region's energy limit (log scale)."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    analysis = figure_data(analysis)

    fig, ax = plt.subplots(figsize=(9.5, 4.5), layout="constrained")
    handles: list[Any] = []
    regions: dict[str, dict[str, Any]] = {}
    floor = np.inf
    for source, s in analysis.metrics["sources"].items():
        w = s.get("worst_contact")
        if not w:
            continue
        g = _pair_rows(analysis, source, w["pair"])
        t = _seconds(analysis, g["time_ns"])
        c = COLORS.get(source)
        handles.append(_plot(ax, t, np.maximum(g["energy_j"].to_numpy(), 1e-6), color=c, lw=1.1,
                             label=f"{_label(source)}: {w['pair']}"))  # fmt: skip
        _plot(ax, t, g["energy_bound_j"], color=c, lw=0.9, ls="--")
        ax.plot([w["impact_time_s"]], [max(w["transferred_energy_j"], 1e-6)], marker="x", color=c, ms=7, ls="none")
        regions.setdefault(w["body_region"], w["limits"])
        floor = min(floor, float(g["energy_bound_j"].min()))
    _shade(ax, analysis)
    for region, lim in sorted(regions.items()):
        handles.append(ax.axhline(lim["energy_limit_j"], color="k", lw=1.2, ls=":",
                                  label=f"energy limit {region} {lim['energy_limit_j']:.2f} J ({lim['energy_limit_source']})"))  # fmt: skip
    handles += [Line2D([], [], color="k", lw=1.1, label="E_j (solid)"), Line2D([], [], color="k", lw=0.9, ls="--", label="Ē_j bound (dashed)"),
                Line2D([], [], color="k", marker="x", ls="none", label="transferred energy at impact")]  # fmt: skip
    ax.set_yscale("log")
    if np.isfinite(floor):
        ax.set_ylim(bottom=max(min(floor, min((lim["energy_limit_j"] for lim in regions.values()), default=floor)) / 30, 1e-4))
    ax.set_xlabel("time since the start of the recording (s)")
    ax.set_ylabel("energy (J, log scale)")
    title = "Directional energy E_j against its bound Ē_j, worst-contact pair per source"
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, **OUTSIDE)
    if regions:
        limits = ", ".join(f"{r} {lim['energy_limit_j']:.2f} J" for r, lim in sorted(regions.items()))
        caption = (f"E_j (solid) against the distance-aware bound Ē_j (dashed) of the pair of each source's worst contact, with "
                   f"the region's ISO/TS 15066 energy limit (dotted: {limits}) and the energy transferred at impact (x); "
                   "shaded: contact windows. Read: whether E_j stays under Ē_j on the approach and the transferred energy "
                   "under the limit.")  # fmt: skip
    else:
        caption = "No source touched the human: no contact pair and no energy limit to draw."
    return fig, Figure("energy.png", title, caption)


# --------------------------------------------------------------------------- Fig. 9: path


def _draw_base(ax: Axes, pose: tuple[float, float, float], foot: tuple[float, float, float, float] | None, color: str, ls: str) -> None:
    x, y, yaw = pose
    if foot is None:
        ax.plot([x], [y], marker="P", color=color, ms=8, ls="none")
        return
    hx, hy, ox, oy = foot
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]]) + np.array([ox, oy])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    xy = corners @ rot.T + np.array([x, y])
    ax.plot(xy[:, 0], xy[:, 1], color=color, lw=0.9, ls=ls)


def ee_path_figure(analysis: Analysis | FigureData) -> tuple[MplFigure, Figure]:
    """Fig. 9: the end-effector path per source in the world x-y plane."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    analysis = figure_data(analysis)
    link = analysis.ee_link
    foot = analysis.footprint
    planar = all(c in analysis.robot for c in ("base_x", "base_y", "base_yaw"))
    fig, ax = plt.subplots(figsize=(9.5, 6), layout="constrained")
    handles: list[Any] = []
    for source, grp in analysis.robot.groupby("source", sort=False):
        ee = analysis.ee_path_m[str(source)]
        c = COLORS.get(str(source), "gray")
        handles.append(ax.plot(ee[:, 0], ee[:, 1], color=c, lw=1.2, label=_label(str(source)))[0])
        ax.plot(ee[0, 0], ee[0, 1], "o", color=c, ms=6, mfc="white")
        ax.plot(ee[-1, 0], ee[-1, 1], "s", color=c, ms=6)
        if planar:
            if source == analysis.robot["source"].iloc[0]:
                _draw_base(ax, tuple(grp[["base_x", "base_y", "base_yaw"]].iloc[0]), foot, "gray", "-")
            _draw_base(ax, tuple(grp[["base_x", "base_y", "base_yaw"]].iloc[-1]), foot, c, "--")
    for human in analysis.humans:
        pts, name = human.points_m, human.name
        if len(pts):
            ax.plot(pts[:, 0], pts[:, 1], color="k", lw=0.8, alpha=0.6)
            ax.plot(pts[-1, 0], pts[-1, 1], marker="x", color="k", ms=7, ls="none")
            ax.annotate(f"{name} ({human.region})", (pts[-1, 0], pts[-1, 1]), textcoords="offset points", xytext=(5, 5), fontsize=8)
    worst = worst_overall(analysis)
    if worst:
        source, w = worst
        g = _pair_rows(analysis, source, w["pair"])
        row = g[g["time_ns"] == w["start_ns"]]
        if len(row):
            ax.plot(row["px"].iloc[0], row["py"].iloc[0], marker="*", color=COLORS.get(source, "k"), ms=14, mec="k", ls="none")
    handles += [Line2D([], [], color="k", marker="o", mfc="white", ls="none", label="start"),
                Line2D([], [], color="k", marker="s", ls="none", label="end"),
                Line2D([], [], color="k", lw=0.8, alpha=0.6, marker="x", label="body part track (x: last)")]  # fmt: skip
    if planar:
        what = "base footprint" if foot else "base origin"
        handles += [Line2D([], [], color="gray", lw=0.9, label=f"{what} at start"),
                    Line2D([], [], color="gray", lw=0.9, ls="--", label=f"{what} at end (source colour)")]  # fmt: skip
    if worst:
        handles.append(Line2D([], [], color=COLORS.get(worst[0], "k"), marker="*", mec="k", ms=12, ls="none",
                              label=f"worst contact ({source_label(worst[0])}, {worst[1]['body_part']})"))  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, world frame)")
    ax.set_ylabel("y (m, world frame)")
    title = f"End-effector path ({link}) per source, top view"
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, **OUTSIDE)
    where = (f" The star marks the worst contact ({source_label(worst[0])}, {worst[1]['pair']} at {worst[1]['start_s']:.2f} s)."
             if worst else " No source touched the human.")  # fmt: skip
    caption = (f"Path of {link} in the world x-y plane per source, from the circle (start) to the square (end), with the robot base "
               f"{'footprint' if foot else 'origin'} at start and end and the tracked body parts." + where +
               " Read: where each controller deviates from the recorded path and how close it came to the body part.")  # fmt: skip
    return fig, Figure("ee_path.png", title, caption)


# --------------------------------------------------------------------------- Fig. 10: internal states


def plotted_pair(analysis: Analysis | FigureData) -> tuple[str, str]:
    """(source, pair) of the internal-states figure: DSEC-Aware's binding pair (replay, else a recorded
    run with the controller's state), else its worst contact, else the worst contact of any source."""
    sources = analysis.metrics["sources"]
    for source in ("dsec", "recorded"):
        s = sources.get(source)
        if s and s.get("binding_pair"):
            return source, str(s["binding_pair"])
    for source in ("dsec", *sources):
        s = sources.get(source)
        if s and s.get("worst_contact"):
            return source, str(s["worst_contact"]["pair"])
    if isinstance(analysis, FigureData):
        return "recorded", analysis.first_pair
    first = analysis.source_pairs("recorded")
    return "recorded", str(first["pair"].iloc[0]) if len(first) else ""


def _legend(ax: Axes, twin: Axes) -> None:
    """One legend for a panel and its twin axis, in a row above the panel (the twin's ticks take the right)."""
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = twin.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=4, fontsize=8, frameon=False,
              borderaxespad=0.2, columnspacing=1.2, handlelength=1.8)


def internal_states_figure(analysis: Analysis | FigureData) -> tuple[MplFigure, Figure]:
    """Fig. 10(a-c) for DSEC-Aware and one pair: energies and powers, speeds and damping, F_imp and f_D."""
    import matplotlib.pyplot as plt

    analysis = figure_data(analysis)

    source, pair = plotted_pair(analysis)
    g = _pair_rows(analysis, source, pair)
    t = _seconds(analysis, g["time_ns"])
    state = str(g["controller_state"].iloc[0]) if len(g) else "recomputed"
    region = str(g["body_region"].iloc[0]) if len(g) else ""
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True, layout="constrained")
    a, b, c = axes
    _plot(a, t, g["energy_j"], color="C3", label="E_j (J)")
    _plot(a, t, g["energy_bound_j"], color="k", ls="--", label="Ē_j bound (J)")
    a.set_ylabel("(a) energy (J)")
    ap = a.twinx()
    _plot(ap, t, g["p_ext_w"], color="C0", lw=0.9, label="P_ext (W)")
    _plot(ap, t, g["p_damp_w"], color="C2", lw=0.9, label="P_damp (W)")
    ap.set_ylabel("power (W)")
    _legend(a, ap)
    _plot(b, t, g["v_proj_mps"], color="C3", label="v_nor, normal (m/s)")
    if "v_tan_mps" in g:
        _plot(b, t, g["v_tan_mps"], color="C2", ls=":", label="v_tan, tangential (m/s)")
    b.set_ylabel("(b) speed (m/s)")
    bd = b.twinx()
    _plot(bd, t, g["d_dsec_nspm"], color="k", lw=0.8, label=f"d_j applied ({DAMPING_UNIT})")
    bd.set_ylabel(f"damping d_j ({DAMPING_UNIT})")
    _legend(b, bd)
    _plot(c, t, g["f_imp_n"], color="C1", label="F_imp predicted (N)")
    c.set_ylabel("(c) predicted impact force (N)")
    lim = region_limits(analysis, region) if region else None
    if lim:
        _force_lines(c, lim, region)
    cd = c.twinx()
    _plot(cd, t, g["danger_index_j"], color="C4", lw=0.9, label="Danger Index f_D (J)")
    cd.set_ylabel("Danger Index f_D (J)")
    _legend(c, cd)
    c.set_xlabel("time since the start of the recording (s)")
    for ax in axes:
        _shade(ax, analysis, [source])
        ax.grid(alpha=0.3)
    title = f"{_label(source)}: internal states of pair {pair} (controller state: {state})"
    fig.suptitle(title, fontsize=11)
    limits = (f"; (c) against F_QS {lim['f_qs_n']:.0f} N (dashed) and F_T {lim['f_t_n']:.0f} N (dotted) of the {region}"
              if lim else "")  # fmt: skip
    caption = (f"Internal states of {_label(source)} for pair {pair} ({state} controller columns): (a) E_j under its bound Ē_j "
               f"with P_damp against P_ext, (b) normal and tangential speed with the applied damping ({DAMPING_UNIT}), (c) the "
               f"predicted impact force and the Danger Index{limits}; shaded: {source_label(source)}'s contact windows (any pair). Read: the dissipated power "
               "holding E_j at Ē_j, and the damping suppressing the normal speed only.")  # fmt: skip
    return fig, Figure("internal_states.png", title, caption)
