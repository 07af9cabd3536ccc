"""The batch figure (the paper's Fig. 6(d)): peak impact force per scenario and controller.

Grouped bars (FI, BEC, DSEC-Aware) per Table II row, mean with sample-std error bars over the
trials, and the ISO/TS 15066 transient limit F_T of each scenario's body region as a short line
over its bars. Draws what :mod:`dsec_replay.metrics.tables` computed.
"""

from __future__ import annotations

import io

from dsec_replay.metrics.names import basis_label, metric_header, source_label
from dsec_replay.metrics.tables import BASES, CONTROLLERS, TABLE2_METRIC, Tables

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
            xs = [i + (j - 1) * bar_w for i, r in enumerate(rows) if r.cells[c].mean is not None]
            means = [r.cells[c].mean or 0.0 for r in rows if r.cells[c].mean is not None]
            errs = [r.cells[c].std or 0.0 for r in rows if r.cells[c].mean is not None]
            if xs:
                ax.bar(xs, means, bar_w, yerr=errs, capsize=3, label=source_label(c))
        for i, r in enumerate(rows):
            for lim in r.limits:
                ax.hlines(lim.f_t_n, i - 0.45, i + 0.45, colors="black", linewidth=1.5)
                ax.annotate(f"F_T {lim.region} {lim.f_t_n:g} N", (i, lim.f_t_n), textcoords="offset points",
                            xytext=(0, 3), ha="center", fontsize=7)  # fmt: skip
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([" / ".join(r.group.values()) or "all" for r in rows], rotation=30, ha="right", fontsize=8)
        ax.set_title(basis_label(basis), fontsize=10)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel(metric_header(TABLE2_METRIC))
    fig.suptitle(f"{metric_header(TABLE2_METRIC)}: mean ± std over trials, ISO/TS 15066 F_T per body region", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
