"""The safety controller's own state next to the recomputed one: recorded (residuals) or simulated.

A recording that carries the controller's state (``/dsec_controller/state``) gives, per pair, what
the controller computed and applied; :func:`recorded_state` reads it once from the run table,
:func:`residuals` compares it with the re-derivation (metrics.json ``controller_state.residual``:
rms, max, medians, correlation; numpy's numbers, one temporary at a time). A replay's log
carries the simulated controller's state (:func:`sim_state`, :data:`SIM_STATE_COLUMNS`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from dsec_replay.io.runtable import RunTable
from dsec_replay.recompute import label_codes
from dsec_replay.sim.spec import float_columns

#: Fields of the recorded controller state -> pairs.parquet columns (what the controller applied).
RECORDED_STATE_FIELDS = {"damping_nspm": "d_dsec_nspm", "p_damp_w": "p_damp_w", "binding": "binding"}


#: Fields compared with the re-derivation (the residual in metrics.json).
RESIDUAL_FIELDS = {"energy_j": "energy_j", "energy_bound_j": "energy_bound_j", "damping_nspm": "d_dsec_nspm"}


#: Simulator log prefixes -> pairs.parquet columns (the simulated controller's own states).
SIM_STATE_COLUMNS = {
    "E": "energy_j", "Ebar": "energy_bound_j", "ebrate": "energy_bound_rate_jps", "pext": "p_ext_w",
    "pdamp": "p_damp_w", "d": "d_dsec_nspm", "bind": "binding", "feasible": "dsec_feasible",
}  # fmt: skip


def recorded_state(rt: RunTable) -> dict[str, dict[str, np.ndarray]]:
    """pair -> field -> (N,) the recorded controller's own state on the run table's grid
    (copies: the analysis goes on without the table's array columns, :meth:`RunTable.without_controller_arrays`)."""
    getter = getattr(rt, "controller_state", None)
    if getter is None:
        return {}
    out: dict[str, dict[str, np.ndarray]] = {}
    for fld in sorted(set(RECORDED_STATE_FIELDS) | set(RESIDUAL_FIELDS)):
        for pair, values in getter(fld).items():
            out.setdefault(pair, {})[fld] = np.asarray(values, dtype=float)
    return out


def residuals(pairs: pd.DataFrame, state: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """Recomputed vs recorded controller state, per field over all pairs (where recorded)."""
    out: dict[str, Any] = {}
    codes, names = label_codes(pairs["pair"])
    code_of = {str(v): k for k, v in enumerate(names)}
    rows_of = {p: pair_rows(codes, code_of.get(p, -2)) for p in state}
    del codes
    for fld, col in RESIDUAL_FIELDS.items():
        values = pairs[col].to_numpy(dtype=float)
        picks: list[tuple[np.ndarray, np.ndarray]] = []  # (recorded, recomputed) of each pair, where recorded
        for pair, fields in state.items():
            if fld not in fields:
                continue
            rec, ours = fields[fld], values[rows_of[pair]]
            if len(ours) != len(rec):
                continue
            ok = np.isfinite(rec)
            picks.append((rec[ok], ours[ok]))
        if not picks:
            continue
        # recorded and recomputed as the two rows of one array: the correlation's own layout
        both = np.empty((2, sum(len(a) for a, _ in picks)))
        at = 0
        for a, b in picks:
            both[0, at:at + len(a)], both[1, at:at + len(a)] = a, b
            at += len(a)
        del picks
        out[col] = residual_stats(both)
        del both
    return out


def pair_rows(codes: np.ndarray, code: int) -> slice | np.ndarray:
    """The rows of ``code``: a slice where they are one block (as recompute writes them), else positions."""
    rows = np.flatnonzero(codes == code)
    if rows.size and rows[-1] - rows[0] + 1 == rows.size:
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


def residual_stats(both: np.ndarray) -> dict[str, Any]:
    """The residual of recomputed (row 1) against recorded (row 0): the numbers
    ``np.sqrt(np.mean(d**2))``, ``np.max(np.abs(d))``, ``np.median`` and ``np.corrcoef`` give, with
    one row-sized temporary at a time instead of their several (the peak of the recorded physics).
    ``both`` is centred in place."""
    r, o = both[0], both[1]
    diff = o - r
    max_abs = abs(float(max(diff.max(), -diff.min())))  # (abs: never -0.0, as np.abs gives)
    diff *= diff
    rms = float(np.sqrt(np.mean(diff)))
    del diff
    n = r.size
    stats: dict[str, Any] = {"samples": int(n), "rms": rms, "max_abs": max_abs,
                             "median_recorded": float(np.median(r)), "median_recomputed": float(np.median(o)),
                             "correlation": None}  # fmt: skip
    if n > 2 and np.std(r) > 0 and np.std(o) > 0:  # np.corrcoef(r, o)[0, 1], its steps on ``both`` in place
        both -= np.average(both, axis=1)[:, None]
        c = np.dot(both, both.T.conj())
        c *= np.true_divide(1, n - 1)
        stddev = np.sqrt(np.diag(c).real)
        c /= stddev[:, None]
        c /= stddev[None, :]
        np.clip(c.real, -1, 1, out=c.real)
        stats["correlation"] = float(c[0, 1])
    return stats


def sim_state(cf_frame: pd.DataFrame, pairs: list[str]) -> dict[str, dict[str, np.ndarray]]:
    out: dict[str, dict[str, np.ndarray]] = {}
    frame_cols = float_columns(cf_frame)
    for p in pairs:
        cols = {col: frame_cols[f"{pre}~{p}"] for pre, col in SIM_STATE_COLUMNS.items() if f"{pre}~{p}" in frame_cols}
        if cols:
            out[p] = cols
    return out
