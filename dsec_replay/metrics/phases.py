"""The energy bound by phase, and what the damping cost per pair (docs/metrics.md).

* **before contact**: samples before the source's first contact starts; **in contact**: samples
  inside any contact window. Only pairs the law can act on count (``monitored`` and
  ``closable``): at contact the bound is E_min and the controller no longer shapes the energy.
* A sample is *over the bound* when E_j / Ē_j > 1 + ``tolerance`` (default 1 %): the law sits
  exactly on its bound when it binds, so 1.000-1.010 is the law working, not a violation.
* **braking** per pair: how long DSEC-Aware's damping was on (``binding``) and how much energy it
  dissipated, the integral of P_damp = d v_proj^2 (J), with the pair's closest distance and
  whether it touched: a pair that costs time and protects nothing shows here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.metrics.blocks import pair_groups

#: E_j / Ē_j up to 1 + this counts as on the bound, not over it.
BOUND_TOLERANCE = 0.01


def _phase(rows: pd.DataFrame, dt_s: float, t0_ns: int, tolerance: float) -> dict[str, Any]:
    if not len(rows):
        return {"max_energy_ratio": None, "pair": None, "time_s": None, "time_over_bound_s": 0.0, "samples": 0}
    ratio = rows["energy_j"].to_numpy() / rows["energy_bound_j"].to_numpy()
    k = int(np.argmax(ratio))
    over = rows.loc[ratio > 1.0 + tolerance, "time_ns"].nunique()
    return {
        "max_energy_ratio": float(ratio[k]),
        "pair": str(rows["pair"].iloc[k]),
        "time_s": (int(rows["time_ns"].iloc[k]) - t0_ns) * 1e-9,
        "time_over_bound_s": float(over) * dt_s,
        "samples": int(rows["time_ns"].nunique()),
    }


def energy_by_phase(
    pairs: pd.DataFrame,
    in_contact: NDArray[np.bool_],
    first_contact_ns: int | None,
    dt_s: float,
    t0_ns: int,
    *,
    tolerance: float = BOUND_TOLERANCE,
) -> dict[str, Any]:
    """E_j / Ē_j before and in contact, for the pairs the law acts on.

    Args:
        pairs: one source's rows.
        in_contact: (N,) per unique time of ``pairs`` (sorted), True inside a contact window.
        first_contact_ns: start of the first contact (None: no contact).
        dt_s: the source's sample period (s).
        t0_ns: the recording's first instant (ns).
        tolerance: relative tolerance of "over the bound".
    """
    # only the columns the phases read (filtering every column of the table dominated: 2.5 s on guidance)
    mask = pairs["monitored"].to_numpy(dtype=bool) & pairs["closable"].to_numpy(dtype=bool)
    acts = pairs.loc[mask, ["time_ns", "pair", "energy_j", "energy_bound_j"]]
    times = np.unique(pairs["time_ns"].to_numpy())
    contact_times = times[in_contact] if len(times) == len(in_contact) else times[:0]
    t = acts["time_ns"].to_numpy()
    before = acts[t < first_contact_ns] if first_contact_ns is not None else acts
    during = acts[np.isin(t, contact_times)] if contact_times.size else acts.iloc[0:0]
    return {
        "tolerance": tolerance,
        "before_contact": _phase(before, dt_s, t0_ns, tolerance),
        "in_contact": _phase(during, dt_s, t0_ns, tolerance),
    }


def braking_by_pair(pairs: pd.DataFrame, dt_s: float, touched: set[str],
                    groups: Mapping[str, pd.DataFrame] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """Per pair with any DSEC damping: braking time (s), dissipated energy (J), closest distance
    (``groups``: :func:`~dsec_replay.metrics.blocks.pair_groups` of ``pairs`` when the caller has it)."""
    out: list[dict[str, Any]] = []
    for name, g in (pair_groups(pairs) if groups is None else groups).items():
        on = g["binding"].to_numpy(dtype=bool)
        if not on.any():
            continue
        out.append(
            {
                "pair": str(name),
                "braking_time_s": float(on.sum()) * dt_s,
                "dissipated_energy_j": float(np.sum(g["p_damp_w"].to_numpy()[on])) * dt_s,
                "peak_damping_nspm": float(g["d_dsec_nspm"].max()),
                "min_distance_m": float(g["distance_m"].min()),
                "touched": str(name) in touched,
            }
        )
    out.sort(key=lambda r: (-r["braking_time_s"], r["pair"]))
    return out


def binding_pair(braking: list[dict[str, Any]]) -> str | None:
    """The pair the law held at its bound longest (None when it never braked)."""
    return braking[0]["pair"] if braking else None
