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
