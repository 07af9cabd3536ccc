"""Body-part tracks for the physics: tracking noise removed without looking into the future.

A tracked body part is noisy (a 30 Hz skeleton tracker has millimetres of jitter), and its
velocity enters v_rel, the impact speed and F_imp. A centred moving average removes the noise but
leaks the future into the past: just before a contact it already "sees" the part being pushed
away, so the approach looks slower than it was (on the quick-start run: 0.20 instead of 0.33 m/s).
:func:`causal_linear_fit` fits a straight line to the past ``window_s`` of samples at every
instant and evaluates it there: unbiased for a part moving at constant velocity, no lag, and it
knows only the past, like the controller being replayed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def causal_linear_fit(points: FloatArray, time_s: FloatArray, window_s: float) -> FloatArray:
    """(N, 3) positions: at each sample, the least-squares line through the samples of the last
    ``window_s`` seconds (inclusive), evaluated at that sample. The first samples use what exists
    (one sample: itself)."""
    x = np.asarray(points, dtype=float)
    t = np.asarray(time_s, dtype=float)
    n = len(t)
    if n == 0 or window_s <= 0.0:
        return x.copy()
    # running sums over [lo, i] with lo the first sample within the window
    lo = np.searchsorted(t, t - window_s - 1e-12, side="left")
    tc = t - t[0]  # conditioning
    c1 = np.concatenate([[0.0], np.cumsum(np.ones(n))])
    ct = np.concatenate([[0.0], np.cumsum(tc)])
    ctt = np.concatenate([[0.0], np.cumsum(tc * tc)])
    hi = np.arange(1, n + 1)
    s1 = c1[hi] - c1[lo]
    st = ct[hi] - ct[lo]
    stt = ctt[hi] - ctt[lo]
    out = np.empty_like(x)
    det = s1 * stt - st * st
    flat = det <= 1e-18 * np.maximum(s1 * stt, 1e-300)
    for k in range(x.shape[1]):
        cx = np.concatenate([[0.0], np.cumsum(x[:, k])])
        ctx = np.concatenate([[0.0], np.cumsum(tc * x[:, k])])
        sx = cx[hi] - cx[lo]
        stx = ctx[hi] - ctx[lo]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(flat, 0.0, (s1 * stx - st * sx) / np.where(flat, 1.0, det))
        intercept = (sx - slope * st) / s1
        out[:, k] = intercept + slope * tc
    return out
