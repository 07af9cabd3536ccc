"""A source's pairs table per pair: contiguous slices where the rows come in pair blocks.

:func:`dsec_replay.recompute.recompute` writes each source's table in pair blocks (every pair's
samples together, pairs in order). The metrics read it pair by pair; a pandas ``groupby`` copies
every column of every group (measured: 25 ms per pass on the guidance fixture's 30 pairs x 10 k
samples, several passes per source), while a slice of a block is a view. Any other row order falls
back to the ``groupby`` (the same groups, in order of first appearance).
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def pair_groups(pairs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Pair name -> its rows (in the table's order), pairs in order of first appearance."""
    if not len(pairs):
        return {}
    codes, names = pd.factorize(pairs["pair"], sort=False)
    if not np.all(codes[1:] >= codes[:-1]):  # not in blocks: each pair's rows where they are
        return {str(k): g for k, g in pairs.groupby("pair", sort=False)}
    bounds = [0, *(np.flatnonzero(np.diff(codes)) + 1).tolist(), len(codes)]
    return {str(names[i]): pairs.iloc[bounds[i] : bounds[i + 1]] for i in range(len(names))}


def aligned_blocks(pairs: pd.DataFrame) -> tuple[np.ndarray, int] | None:
    """``(times, n_pairs)`` when the table is ``n_pairs`` pair blocks over one strictly increasing
    time vector ``times`` (a recompute's table: row ``k * len(times) + i`` is pair k at
    ``times[i]``), so that per-time reductions are reductions over a ``(n_pairs, len(times))``
    reshape; None for any other layout (callers then group by time)."""
    if not len(pairs):
        return None
    codes, names = pd.factorize(pairs["pair"], sort=False)
    n_pairs = len(names)
    if len(codes) % n_pairs or not np.all(codes[1:] >= codes[:-1]):
        return None
    t = pairs["time_ns"].to_numpy().reshape(n_pairs, -1)
    if np.any(codes.reshape(n_pairs, -1) != np.arange(n_pairs)[:, None]):  # equal-sized blocks
        return None
    times = t[0]
    if (len(times) > 1 and not bool(np.all(times[1:] > times[:-1]))) or not bool(np.all(t == times)):
        return None
    return times, n_pairs


def unique_times(pairs: pd.DataFrame) -> np.ndarray:
    """The sorted distinct ``time_ns`` of a pairs table: the blocks' time vector when the table is
    aligned pair blocks (:func:`aligned_blocks`), else by one sort. (``np.unique`` takes a hash
    path for integers in numpy >= 2.3: 3 s for the 9 M rows of a 10-minute run here, a sort 0.7 s.)"""
    aligned = aligned_blocks(pairs)
    if aligned is not None:
        return aligned[0]
    t = np.sort(pairs["time_ns"].to_numpy())
    return t[np.r_[True, t[1:] != t[:-1]]] if len(t) else t
