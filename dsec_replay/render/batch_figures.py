"""The batch figure (the paper's Fig. 6(d)): peak impact force per scenario and controller.

Grouped bars (FI, BEC, DSEC-Aware) per Table II row, mean with sample-std error bars over the
trials, and the ISO/TS 15066 transient limit F_T of each scenario's body region as a short line
over its bars. Draws what :mod:`dsec_replay.metrics.tables` computed.
"""

from __future__ import annotations

import io
from typing import Any

from dsec_replay.metrics.names import basis_label, metric_header, source_label
from dsec_replay.metrics.tables import BASES, CONTROLLERS, TABLE2_METRIC, Tables

#: One colour per controller, the same in every panel.
COLOURS = {"fi": "tab:red", "bec": "tab:blue", "dsec": "tab:green"}

CAPTION = (
    "Peak impact force per scenario (bars: FI, BEC, DSEC-Aware; height the mean, error bar the sample standard "
    "deviation over trials, none for a single trial; a missing bar has no value, see Table II's notes). The black "
    "line over each scenario is the ISO/TS 15066 transient force limit F_T of the body region hit there: a bar "
    "below its line stays within the limit. One panel per basis (Recorded: what the robots did; Replayed: the same "
    "runs in the simulator under each controller)."
)


def peak_force_png(t: Tables) -> bytes | None:
    """PNG of Table II (one panel per basis with rows), or None when Table II is empty."""
    panels = [b for b in BASES if any(r.basis == b for r in t.table2)]
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = max(6.0, 1.6 * max(sum(r.basis == b for r in t.table2) for b in panels) + 2.0)
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels) * 0.75, 4.4), dpi=100, squeeze=False,
                             sharey=True)  # fmt: skip
    bar_w = 0.8 / len(CONTROLLERS)
    for ax, basis in zip(axes[0], panels, strict=True):
        rows = [r for r in t.table2 if r.basis == basis]
        for j, c in enumerate(CONTROLLERS):
            shown = [(i + (j - 1) * bar_w, r.cells[c]) for i, r in enumerate(rows) if r.cells[c].mean is not None]
            if not shown:
                continue
            ax.bar([x for x, _ in shown], [cl.mean or 0.0 for _, cl in shown], bar_w, label=source_label(c),
                   color=COLOURS[c])  # fmt: skip
            spread = [(x, cl.mean or 0.0, cl.std) for x, cl in shown if cl.std is not None]  # none for one trial
            if spread:
                ax.errorbar([x for x, _, _ in spread], [m for _, m, _ in spread], yerr=[e for _, _, e in spread],
                            fmt="none", ecolor="black", capsize=3, linewidth=1)  # fmt: skip
        for i, r in enumerate(rows):
            for lim in r.limits:
                ax.hlines(lim.f_t_n, i - 0.45, i + 0.45, colors="black", linewidth=1.5)
                ax.annotate(f"F_T {lim.region} {lim.f_t_n:g} N", (i, lim.f_t_n), textcoords="offset points",
                            xytext=(0, 3), ha="center", fontsize=7)  # fmt: skip
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([" / ".join(r.group.values()) or "all" for r in rows], rotation=30, ha="right", fontsize=8)
        ax.set_title(basis_label(basis), fontsize=10)
        tops = [(cl.mean or 0.0) + (cl.std or 0.0) for r in rows for cl in r.cells.values()]
        tops += [lim.f_t_n for r in rows for lim in r.limits]
        ax.set_ylim(0.0, 1.15 * max([*tops, 1.0]))
    handles: dict[str, Any] = {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    order = [source_label(c) for c in CONTROLLERS if source_label(c) in handles]
    fig.legend([handles[k] for k in order], order, loc="lower center", ncol=len(order), fontsize=8, frameon=False)
    axes[0][0].set_ylabel(metric_header(TABLE2_METRIC))
    fig.suptitle(f"{metric_header(TABLE2_METRIC)}: mean ± std over trials, ISO/TS 15066 F_T per body region", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
