"""The per-run figures and ``report.md`` of ``analyze`` (renderers: they draw what the metrics say).

Every figure carries the limit it is judged against: the ISO/TS 15066 F_QS / F_T of the
contacted region on the force plot, E_j = Ē_j (and the 1 % tolerance) on the energy plot, and
the internal-states figure (Fig. 10 style) shows the pair the plotted controller actually held
at its bound, named in its title, with P_damp beside P_ext.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dsec_replay.model.robot import BASE_COORDINATES

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis

COLORS = {"recorded": "C0", "fi": "C1", "bec": "C2", "dsec": "C3"}
LABELS = {"recorded": "recorded", "fi": "FI (replay)", "bec": "BEC (replay)", "dsec": "DSEC-Aware (replay)"}


def figures(analysis: Analysis, out: Path) -> list[str]:
    """Draw every figure into the folder ``out``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = int(analysis.metrics["input"]["start_ns"])
    names = [_force(analysis, out, plt, t0), _energy_ratio(analysis, out, plt, t0), _ee_path(analysis, out, plt)]
    names.append(_internal_states(analysis, out, plt, t0))
    return names


def _save(fig: Any, out: Path, name: str) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _force(analysis: Analysis, out: Path, plt: Any, t0: int) -> str:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    limits: dict[str, Any] = {}
    for source, grp in analysis.robot.groupby("source", sort=False):
        t = (grp["time_ns"].to_numpy() - t0) * 1e-9
        ax.plot(t, grp["contact_force_n"], color=COLORS.get(str(source)), label=LABELS.get(str(source), str(source)))
        for c in analysis.metrics["sources"].get(str(source), {}).get("contacts", []):
            limits.setdefault(c["body_region"], c["limits"])
            ax.axvspan(c["start_s"], max(c["end_s"], c["start_s"] + 0.004), color=COLORS.get(str(source)), alpha=0.08)
    for region, lim in sorted(limits.items()):
        ax.axhline(lim["f_t_n"], color="k", ls="--", lw=0.9, label=f"F_T {region} ({lim['f_t_n']:.0f} N, transient)")
        ax.axhline(lim["f_qs_n"], color="k", ls=":", lw=0.9, label=f"F_QS {region} ({lim['f_qs_n']:.0f} N, quasi-static)")
    end = analysis.metrics["input"]["duration_s"]
    ax.axvline(end, color="gray", lw=0.8, ls="-.", label=f"end of the recording ({end:.2f} s)")
    ax.set_xlabel("time (s); shaded: contacts")
    ax.set_ylabel("contact force (N)")
    ax.set_title("Contact force (recorded: wrist sensor |F|; replays: simulated)")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    return _save(fig, out, "force_time.png")


def _energy_ratio(analysis: Analysis, out: Path, plt: Any, t0: int) -> str:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    p = analysis.pairs
    acts = p[p["monitored"].to_numpy(dtype=bool) & p["closable"].to_numpy(dtype=bool)]
    ratio = acts.assign(ratio=acts["energy_j"] / acts["energy_bound_j"])
    tol = 0.01
    for source, grp in ratio.groupby("source", sort=False):
        series = grp.groupby("time_ns")["ratio"].max()
        t = (series.index.to_numpy() - t0) * 1e-9
        ax.plot(t, series.to_numpy(), color=COLORS.get(str(source)), label=LABELS.get(str(source), str(source)))
        first = analysis.metrics["sources"].get(str(source), {}).get("first_contact_s")
        if first is not None:
            ax.axvline(first, color=COLORS.get(str(source)), lw=0.7, ls="-.")
    ax.axhline(1.0, color="k", lw=0.9, ls="--", label="E_j = Ē_j (the bound)")
    ax.axhline(1.0 + tol, color="k", lw=0.6, ls=":", label="1 % tolerance")
    top = float(ratio["ratio"].max()) if len(ratio) else 1.0
    cap = 3.0
    ax.set_ylim(0.0, min(max(1.2, 1.05 * top), cap))
    ax.set_xlabel("time (s); dash-dot: first contact of each source")
    ax.set_ylabel("max over controllable pairs of E_j / Ē_j (-)" + (f", clipped at {cap:g}" if top > cap else ""))
    ax.set_title("Directional energy against its distance-dependent bound")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, "energy_ratio.png")


def _ee_path(analysis: Analysis, out: Path, plt: Any) -> str:
    """Fig. 9 style: the end-effector path per source, top view (m)."""
    model = analysis.model
    fig, ax = plt.subplots(figsize=(6.5, 5))
    link = "ee_link" if "ee_link" in model.link_names else model.link_names[-1]
    for source, grp in analysis.robot.groupby("source", sort=False):
        q = np.zeros((len(grp), model.nv))
        for i, name in enumerate(model.coordinate_names):
            col = name if name in BASE_COORDINATES else f"q_{name}"
            q[:, i] = grp[col].to_numpy() if col in grp else 0.0
        _, ee = model.link_placement(model.kinematics(q), link)
        c = COLORS.get(str(source))
        ax.plot(ee[:, 0], ee[:, 1], color=c, label=LABELS.get(str(source), str(source)))
        ax.plot(ee[0, 0], ee[0, 1], "o", color=c, ms=4)
        ax.plot(ee[-1, 0], ee[-1, 1], "s", color=c, ms=4)
    for name, part in analysis.run_table.human_parts().items():
        pts = part.point_m[np.all(np.isfinite(part.point_m), axis=1)]
        if len(pts):
            ax.scatter(pts[:, 0].mean(), pts[:, 1].mean(), marker="x", color="k")
            ax.annotate(name, (pts[:, 0].mean(), pts[:, 1].mean()), textcoords="offset points", xytext=(4, 4))
    ax.axis("equal")
    ax.set_xlabel("x (m, world)")
    ax.set_ylabel("y (m, world)")
    ax.set_title("End-effector path per source (top view; o start, s end, x body parts)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, "ee_path.png")


def _plotted(analysis: Analysis) -> tuple[str, str]:
    """(source, pair) of the internal-states figure: DSEC-Aware's binding pair (replay, else a
    recorded run with the controller's state), else the worst contact of any source."""
    sources = analysis.metrics["sources"]
    for source in ("dsec", "recorded"):
        s = sources.get(source)
        if s and s.get("binding_pair"):
            return source, str(s["binding_pair"])
    for source, s in sources.items():
        if s.get("worst_contact"):
            return source, str(s["worst_contact"]["pair"])
    return "recorded", str(analysis.pairs["pair"].iloc[0]) if len(analysis.pairs) else ""


def _internal_states(analysis: Analysis, out: Path, plt: Any, t0: int) -> str:
    """Fig. 10 style for one source and its binding pair: (a) E_j and Ē_j, (b) P_ext and P_damp,
    (c) normal and tangential speed with the applied damping, (d) Danger Index and F_imp."""
    source, pair = _plotted(analysis)
    p = analysis.pairs
    grp = p[(p["source"] == source) & (p["pair"] == pair)]
    t = (grp["time_ns"].to_numpy() - t0) * 1e-9
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    state = str(grp["controller_state"].iloc[0]) if len(grp) else "recomputed"
    axes[0].plot(t, grp["energy_j"], color="C3", label="E_j (J)")
    axes[0].plot(t, grp["energy_bound_j"], color="k", ls="--", label="Ē_j (J)")
    axes[0].set_ylabel("energy (J)")
    axes[1].plot(t, grp["p_ext_w"], color="C0", label="P_ext (W)")
    axes[1].plot(t, -grp["p_damp_w"], color="C3", label="-P_damp = -d v² (W)")
    axes[1].set_ylabel("power (W)")
    axes[2].plot(t, grp["v_proj_mps"], color="C3", label="normal v_proj (m/s)")
    axes[2].plot(t, grp["v_tan_mps"], color="C2", ls=":", label="tangential (m/s)")
    axes[2].set_ylabel("speed (m/s)")
    axd = axes[2].twinx()
    axd.plot(t, grp["d_dsec_nspm"], color="k", lw=0.8, label="d_c,j (N s/m)")
    axd.set_ylabel("damping d_c,j (N s/m)")
    axd.legend(fontsize=7, loc="upper right")
    axes[3].plot(t, grp["danger_index_j"], color="C4", label="Danger Index f_D (J)")
    axes[3].set_ylabel("Danger Index (J)")
    ax4 = axes[3].twinx()
    ax4.plot(t, grp["f_imp_n"], color="gray", lw=0.8, label="predicted F_imp (N)")
    ax4.set_ylabel("predicted F_imp (N)")
    ax4.legend(fontsize=7, loc="upper right")
    axes[3].set_xlabel("time (s)")
    axes[0].set_title(f"{LABELS.get(source, source)}: internal states of its binding pair {pair}\n"
                      f"(controller state: {state})")  # fmt: skip
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    return _save(fig, out, "internal_states.png")


def _fmt(x: Any, spec: str = ".1f") -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return format(x, spec)
    return str(x)


def report_markdown(analysis: Analysis, names: Sequence[str]) -> str:
    """``report.md``: headline per source with provenance, then the evidence and the model."""
    m = analysis.metrics
    lines = [
        f"# dsec-replay analysis of `{Path(m['input']['path']).name}`",
        "",
        f"- input sha256 `{m['input']['sha256']}`, format {m['input']['format']}, "
        f"duration {m['input']['duration_s']:.2f} s",
        f"- model {m['model']['name']} ({m['model']['source']}), {m['model']['total_mass_kg']:.1f} kg, "
        f"urdf sha256 `{m['model']['urdf_sha256'][:16]}...`",
        f"- tool dsec-replay {m['tool']['version']}",
        "",
        "Sources: *recorded* is the physics recomputed on the recording; *fi*, *bec*, *dsec* are the same run "
        "re-simulated under fixed impedance, BEC and DSEC-Aware.",
        "",
        "## Worst contact per source",
        "",
        "| source | pair | start (s) | impact speed (m/s) | predicted F_imp at impact (N) | peak force (N) | force kind "
        "| F_T (N) | Danger Index at impact (J) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for source, s in m["sources"].items():
        w = s.get("worst_contact")
        if not w:
            lines.append(f"| {source} | no contact | | | | | | | |")
            continue
        lines.append(
            f"| {source} | {w['pair']} | {w['start_s']:.3f} | {w['impact_speed_mps']:.3f} | "
            f"{w['predicted_impact_force_n']:.1f} | {w['peak_force_n']:.1f} | {w['force_kind']} | "
            f"{w['limits']['f_t_n']:.0f} | {w['danger_index']:.3f} |"
        )
    lines += [
        "",
        "## Energy bound by phase (pairs the law can act on; over = E_j/Ē_j > 1 + 1 %)",
        "",
        "| source | max E_j/Ē_j before contact | pair, time (s) | time over before (s) | max E_j/Ē_j in contact "
        "| time over in contact (s) |",
        "|---|---|---|---|---|---|",
    ]
    for source, s in m["sources"].items():
        b = s["energy_bound"]["before_contact"]
        c = s["energy_bound"]["in_contact"]
        where = f"{b['pair']}, {b['time_s']:.3f}" if b["pair"] else "n/a"
        lines.append(
            f"| {source} | {_fmt(b['max_energy_ratio'], '.3f')} | {where} | {b['time_over_bound_s']:.3f} | "
            f"{_fmt(c['max_energy_ratio'], '.3f')} | {c['time_over_bound_s']:.3f} |"
        )
    lines += [
        "",
        "## Hazard horizon (apart, within 0.3 m or 0.5 s of contact)",
        "",
        "| source | peak predicted F_imp (N) | pair, time (s), distance (m) | peak Danger Index (J) | pair, time (s), distance (m) |",
        "|---|---|---|---|---|",
    ]
    for source, s in m["sources"].items():
        h = s["hazard"]

        def at(key: str, h: dict[str, Any] = h) -> str:
            a = h.get(key)
            return "n/a" if not a else f"{a['pair']}, {a['time_s']:.3f}, {a['distance_m']:.3f}"

        lines.append(
            f"| {source} | {_fmt(h['peak_predicted_impact_force_n'])} | {at('peak_predicted_impact_force_n_at')} | "
            f"{_fmt(h['peak_danger_index'], '.3f')} | {at('peak_danger_index_at')} |"
        )
    lines += ["", "## DSEC-Aware braking per pair", "", "| source | pair | braking (s) | dissipated (J) | closest (m) | touched |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for source, s in m["sources"].items():
        for r in s.get("braking", []):
            lines.append(f"| {source} | {r['pair']} | {r['braking_time_s']:.3f} | {r['dissipated_energy_j']:.3f} | "
                         f"{r['min_distance_m']:.3f} | {_fmt(r['touched'])} |")  # fmt: skip
    geometry = m["model"].get("geometry") or []
    lines += ["", f"## Collision geometry ({m['model'].get('primitives_source', 'n/a')})", "",
              "| link | geometry |", "|---|---|"]  # fmt: skip
    if geometry:
        lines += [f"| {g['link']} | {g['description']} |" for g in geometry]
    else:
        by_link: dict[str, list[str]] = {}
        for p in m["model"].get("primitives", []):
            by_link.setdefault(p["link"], []).append(f"{p['name']} ({p['shape']})")
        lines += [f"| {lk} | {', '.join(v)} |" for lk, v in by_link.items()]
    lines += ["", "## Human model", "", "| part | region | radius (m) | radius from | track |", "|---|---|---|---|---|"]
    for h in m.get("human_model", []):
        lines.append(f"| {h['part']} | {h['region']} | {h['radius_m']:.3f} | {h['radius_source']} | {h['track']} |")
    sens = m.get("sensitivity")
    if sens:
        lines += ["", f"## Sensitivity to a ±{sens['human_position_error_m'] * 100:.0f} cm human-position error (recorded)", ""]
        dep = sens["depends_on_tracking"]
        lines.append("The headline depends on the tracking: " + (", ".join(dep) if dep else "no (same worst pair, "
                     "same verdict against F_T, same touched parts)") + ".")  # fmt: skip
        lines += ["", "| quantity | nominal | min | max |", "|---|---|---|---|"]
        for key, r in sens["headline"].items():
            if "min" in r:
                lines.append(f"| {key} | {_fmt(r['nominal'], '.3f')} | {_fmt(r['min'], '.3f')} | {_fmt(r['max'], '.3f')} |")
    warnings = m.get("warnings") or []
    if warnings:
        lines += ["", "## Warnings", "", *[f"- {w}" for w in warnings]]
    lines += ["", *[f"![{f}](figures/{f})" for f in names], ""]
    return "\n".join(lines)
