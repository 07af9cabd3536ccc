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

from dsec_replay.metrics.blocks import pair_groups, unique_times

#: E_j / Ē_j up to 1 + this counts as on the bound, not over it.
BOUND_TOLERANCE = 0.01


def _phase(t: NDArray[np.int64], slot: NDArray[np.int64], pair: pd.Series, e: NDArray[np.float64],
           eb: NDArray[np.float64], n_times: int, dt_s: float, t0_ns: int, tolerance: float) -> dict[str, Any]:
    """One phase of rows (their times, their times' slots among the source's sorted unique times,
    pairs and energies)."""
    if not len(t):
        return {"max_energy_ratio": None, "pair": None, "time_s": None, "time_over_bound_s": 0.0, "samples": 0}
    ratio = e / eb
    k = int(np.argmax(ratio))
    over = _distinct(slot[ratio > 1.0 + tolerance], n_times)
    return {
        "max_energy_ratio": float(ratio[k]),
        "pair": str(pair.iloc[k]),
        "time_s": (int(t[k]) - t0_ns) * 1e-9,
        "time_over_bound_s": float(over) * dt_s,
        "samples": _distinct(slot, n_times),
    }


def _distinct(slot: NDArray[np.int64], n_times: int) -> int:
    """How many distinct times the rows of these slots cover (a count per slot: no sort, no hash)."""
    return int(np.count_nonzero(np.bincount(slot, minlength=n_times))) if len(slot) else 0


def energy_by_phase(
    pairs: pd.DataFrame,
    in_contact: NDArray[np.bool_],
    first_contact_ns: int | None,
    dt_s: float,
    t0_ns: int,
    *,
    tolerance: float = BOUND_TOLERANCE,
    times: NDArray[np.int64] | None = None,
) -> dict[str, Any]:
    """E_j / Ē_j before and in contact, for the pairs the law acts on.

    Args:
        pairs: one source's rows.
        in_contact: (N,) per unique time of ``pairs`` (sorted), True inside a contact window.
        first_contact_ns: start of the first contact (None: no contact).
        dt_s: the source's sample period (s).
        t0_ns: the recording's first instant (ns).
        tolerance: relative tolerance of "over the bound".
        times: the sorted unique times of ``pairs`` when the caller has them.
    """
    # only the rows and columns the phases read (filtering every column of the table dominated: 2.5 s on guidance)
    mask = pairs["monitored"].to_numpy(dtype=bool) & pairs["closable"].to_numpy(dtype=bool)
    rows = np.flatnonzero(mask)
    times = unique_times(pairs) if times is None else times
    t = pairs["time_ns"].to_numpy()[rows]
    slot = np.searchsorted(times, t)  # every row's time is one of ``times``
    e = pairs["energy_j"].to_numpy()[rows]
    eb = pairs["energy_bound_j"].to_numpy()[rows]
    pair = pairs["pair"]
    phases = {}
    if first_contact_ns is not None:
        phases["before_contact"] = np.flatnonzero(t < first_contact_ns)
    else:
        phases["before_contact"] = np.arange(len(t))
    if len(times) == len(in_contact) and bool(in_contact.any()):
        phases["in_contact"] = np.flatnonzero(in_contact[slot])
    else:
        phases["in_contact"] = np.zeros(0, dtype=np.int64)
    out: dict[str, Any] = {"tolerance": tolerance}
    for name, sel in phases.items():
        out[name] = _phase(t[sel], slot[sel], pair.iloc[rows[sel]] if len(sel) else pair.iloc[:0], e[sel], eb[sel],
                           len(times), dt_s, t0_ns, tolerance)  # fmt: skip
    return out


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
