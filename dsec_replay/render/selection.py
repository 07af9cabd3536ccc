"""Which pairs the timeline and the export show, and how they are named (no drawing here).

* Names: entity-path and topic parts Rerun, PlotJuggler and Foxglove take unescaped
  (:func:`path_part`); a source by its display label (:func:`source_part`, from
  :mod:`dsec_replay.metrics.names`); a pair as ``<primitive>/<part>`` (:func:`pair_part`).
* Ranking (:func:`ranked_pairs`): the pairs in contact (metrics.json ``sources.<s>.contacts``,
  largest peak force first), then by decreasing max ``E_j / Ē_j``; ``TOP_PAIRS`` of them are
  shown. Each pair carries the ISO/TS 15066 limits of its body region: those the contact metrics
  used, else the body model's (``metrics.json`` ``body_model.profile``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.metrics.names import source_label

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis

FloatArray = NDArray[np.float64]

SOURCES = ("recorded", "fi", "bec", "dsec")
#: Pairs per source with series in the timeline and topics in run.mcap (the first: the worst).
TOP_PAIRS = 4
_UNSAFE = re.compile(r"[^A-Za-z0-9_.\-]")


def path_part(name: str) -> str:
    """``name`` as one entity-path part Rerun takes unescaped (other characters become ``_``)."""
    return _UNSAFE.sub("_", str(name)) or "_"


def source_part(source: str) -> str:
    """The path part of a source: its display label (``dsec`` -> ``DSEC-Aware``)."""
    return path_part(source_label(source))


def pair_part(primitive: str, body_part: str) -> str:
    """``<primitive>/<part>``: the pair as two path parts (``ee_sphere/right_hand``)."""
    return f"{path_part(primitive)}/{path_part(body_part)}"


@dataclass(frozen=True)
class PairInfo:
    """One robot-primitive/body-part pair of a source, as the timeline and the export show it."""

    pair: str
    primitive: str
    body_part: str
    body_region: str
    #: ISO/TS 15066 limits of the region: f_qs_n (N), f_t_n (N), energy_limit_j (J); may be empty.
    limits: dict[str, float]

    @property
    def path(self) -> str:
        return pair_part(self.primitive, self.body_part)


def source_order(analysis: Analysis) -> list[str]:
    """Sources present in the analysis, in display order."""
    present = [str(s) for s in analysis.robot["source"].unique()]
    return [s for s in SOURCES if s in present] + [s for s in present if s not in SOURCES]


def contacts_of(analysis: Analysis, source: str) -> list[dict[str, Any]]:
    """metrics.json ``sources.<source>.contacts`` (empty when absent)."""
    return list(((analysis.metrics.get("sources") or {}).get(source) or {}).get("contacts") or [])


def _region_limits(
    analysis: Analysis, region: str, contacts: Sequence[dict[str, Any]]
) -> dict[str, float]:
    for c in contacts:  # the limits the contact metrics used
        if c.get("body_region") == region and c.get("limits"):
            lim = c["limits"]
            return {
                k: float(lim[k])
                for k in ("f_qs_n", "f_t_n", "energy_limit_j")
                if lim.get(k) is not None
            }
    from dsec_replay.physics.body_model import load_body_model

    profile = str((analysis.metrics.get("body_model") or {}).get("profile") or "iso15066")
    try:
        reg = load_body_model(profile).region(region)
    except InputError:
        return {}
    return {
        "f_qs_n": reg.f_qs_n,
        "f_t_n": reg.transient_force_limit_n(),
        "energy_limit_j": reg.energy_limit_j(),
    }


def pairs_by_source(analysis: Analysis) -> dict[str, pd.DataFrame]:
    """The ``pairs`` table by source (the analysis keeps one table per source: nothing is split)."""
    return dict(analysis.pair_tables)


def ranked_pairs(
    analysis: Analysis, source: str, pairs: pd.DataFrame | None = None
) -> list[PairInfo]:
    """Pairs of a source, worst first: pairs in contact (largest peak force first), then by
    decreasing max ``E_j / Ē_j`` (ties by name). ``pairs``: the source's rows, if at hand."""
    if pairs is None:
        pairs = analysis.source_pairs(source)
    if not len(pairs):
        return []
    contacts = contacts_of(analysis, source)
    peak_force: dict[str, float] = {}
    for c in contacts:
        peak_force[str(c["pair"])] = max(
            peak_force.get(str(c["pair"]), 0.0), float(c["peak_force_n"])
        )
    ratio = energy_ratio(pairs["energy_j"].to_numpy(), pairs["energy_bound_j"].to_numpy())
    # per pair its largest ratio (NaN skipped, as a groupby max) and its first row, from the
    # pair column's codes (no per-row Python strings: 1 M rows on a guidance run)
    codes, names = pd.factorize(pairs["pair"], sort=False)
    if np.all(codes[1:] >= codes[:-1]):  # pair blocks: each pair's first row and maximum by segment
        at = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
        highest = np.fmax.reduceat(ratio, at)
    else:
        highest = np.full(len(names), np.nan)
        np.fmax.at(highest, codes, ratio)
        _, at = np.unique(codes, return_index=True)
    peak = dict(zip((str(n) for n in names), highest.tolist(), strict=True))
    order = sorted(peak, key=lambda p: (p not in peak_force, -peak_force.get(p, 0.0), -float(peak[p]), p))
    first = pairs[["pair", "primitive", "body_part", "body_region"]].iloc[np.sort(at)]
    # each pair's labels as Python strings once (``DataFrame.at`` cost ~0.3 ms a call on these
    # categorical columns), each region's limits once (a body-model lookup each)
    labels: dict[str, tuple[str, str, str]] = {
        str(pair): (str(prim), str(part), str(region))
        for pair, prim, part, region in zip(*(first[c].tolist() for c in first.columns), strict=True)
    }
    limits = {r: _region_limits(analysis, r, contacts) for r in {lab[2] for lab in labels.values()}}
    return [PairInfo(p, *labels[p], dict(limits[labels[p][2]])) for p in order]


def energy_ratio(energy_j: FloatArray, bound_j: FloatArray) -> FloatArray:
    """``E_j / Ē_j`` (-), the singular bound guarded.

    +inf where ``Ē_j <= 0 J`` and ``E_j > 0 J``; 0 where ``E_j = 0 J`` and ``Ē_j <= 0 J``.
    """
    e = np.asarray(energy_j, dtype=float)
    b = np.asarray(bound_j, dtype=float)
    out = np.zeros_like(e)
    pos = b > 0.0
    np.divide(e, b, out=out, where=pos)
    out[~pos & (e > 0.0)] = np.inf
    return out
