"""The far-field hazard view: predicted impact force and Danger Index over a horizon.

Not a contact metric: what *would* happen if the approach in progress ended in a contact now.
A sample counts when the pair is apart (distance > 0) and within ``hazard_distance_m`` (default
0.3 m) or its time to contact distance / v_rel is at most ``hazard_time_s`` (default 0.5 s,
closing pairs only), and only pairs the robot can close (a bumper far below a hand never hits
it). Each peak names its pair, time and distance.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

HAZARD_DISTANCE_M = 0.3
HAZARD_TIME_S = 0.5


def hazard(
    pairs: pd.DataFrame, t0_ns: int, *, distance_m: float = HAZARD_DISTANCE_M, time_s: float = HAZARD_TIME_S
) -> dict[str, Any]:
    """Peaks of predicted F_imp (N) and Danger Index (J) over the horizon, with where/when."""
    d = pairs["distance_m"].to_numpy()
    v = pairs["v_rel_mps"].to_numpy()
    closing = v > 0.0
    ttc = np.full(len(d), np.inf)
    np.divide(d, v, out=ttc, where=closing & (d > 0.0))
    closable = pairs["closable"].to_numpy(dtype=bool) if "closable" in pairs else np.ones(len(d), dtype=bool)
    inside = (d > 0.0) & closable & ((d <= distance_m) | (ttc <= time_s))
    rows = np.flatnonzero(inside)  # the peaks' rows by position (filtering every column cost more than the rest)
    out: dict[str, Any] = {"horizon": {"distance_m": distance_m, "time_to_contact_s": time_s}, "samples": int(rows.size)}
    for key, col in (("peak_predicted_impact_force_n", "f_imp_n"), ("peak_danger_index", "danger_index_j")):
        if not rows.size:
            out[key] = None
            out[f"{key}_at"] = None
            continue
        values = pairs[col].to_numpy()
        k = int(rows[int(np.argmax(values[rows]))])
        out[key] = float(values[k])
        out[f"{key}_at"] = {
            "pair": str(pairs["pair"].iloc[k]),
            "time_s": (int(pairs["time_ns"].iloc[k]) - t0_ns) * 1e-9,
            "distance_m": float(d[k]),
        }
    return out
