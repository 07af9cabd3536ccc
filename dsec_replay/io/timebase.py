"""Time bases: header stamps or log (receive) times, and the skew between them.

Every message has a log time (bag time, MCAP ``log_time``: when the recorder received it).
Stamped messages also carry ``header.stamp`` (when the publisher says the data was taken).
The default time base is ``header``; a topic without a header (Twist, String, TFMessage as a
whole) or whose stamps are all zero (publisher never set them) uses log time, and the
fallback is reported, never silent. The skew ``header - log`` (ns) is measured per topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import UsageError

IntArray = NDArray[np.int64]

TIME_BASES = ("header", "log")


def check_time_base(time_base: str) -> str:
    """Validate a ``--time-base`` value (``header`` | ``log``)."""
    if time_base not in TIME_BASES:
        msg = f"--time-base must be 'header' or 'log', got {time_base!r}"
        raise UsageError(msg)
    return time_base


def time_to_ns(stamp: Any) -> int | None:
    """A ROS time object as int ns, or None when it is not a time.

    Accepts ``sec``/``nanosec`` (rosbags, ROS 2), ``secs``/``nsecs`` (genpy / mcap-ros1),
    and objects with ``to_nsec()``.
    """
    sec = getattr(stamp, "sec", None)
    if sec is not None:
        return int(sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
    secs = getattr(stamp, "secs", None)
    if secs is not None:
        return int(secs) * 1_000_000_000 + int(getattr(stamp, "nsecs", 0))
    to_nsec = getattr(stamp, "to_nsec", None)
    if callable(to_nsec):
        return int(to_nsec())
    return None


def header_stamp_ns(msg: Any) -> int | None:
    """``msg.header.stamp`` in int ns, or None for a message without a header."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    return time_to_ns(stamp)


@dataclass(frozen=True)
class Skew:
    """Header-minus-log time of one topic (ns).

    Attributes:
        n: number of messages with a header stamp.
        median_ns: median of ``header - log`` (ns; negative = stamped before it was logged,
            the usual case: transport delay).
        max_abs_ns: largest ``|header - log|`` (ns).
        min_ns: smallest ``header - log`` (ns).
        max_ns: largest ``header - log`` (ns).
    """

    n: int
    median_ns: int
    max_abs_ns: int
    min_ns: int
    max_ns: int

    def as_dict(self) -> dict[str, int]:
        """Plain data."""
        return {
            "n": self.n,
            "median_ns": self.median_ns,
            "max_abs_ns": self.max_abs_ns,
            "min_ns": self.min_ns,
            "max_ns": self.max_ns,
        }


def measure_skew(log_ns: IntArray, header_ns: IntArray) -> Skew | None:
    """Skew statistics of paired log and header times (ns); None when there are none."""
    log = np.asarray(log_ns, dtype=np.int64)
    hdr = np.asarray(header_ns, dtype=np.int64)
    if log.size == 0:
        return None
    d = hdr - log
    # The median of int64 via float64 is exact below 2**53 ns (104 days of skew).
    med = int(np.round(np.median(d.astype(np.float64))))
    return Skew(int(d.size), med, int(np.max(np.abs(d))), int(d.min()), int(d.max()))


@dataclass(frozen=True)
class TimeChoice:
    """The time base actually used for one topic.

    Attributes:
        topic: topic name.
        requested: ``header`` | ``log``.
        used: ``header`` | ``log``.
        reason: why ``used`` differs from ``requested`` (None when it does not).
        skew: header-vs-log skew (None for a topic without header stamps).
    """

    topic: str
    requested: str
    used: str
    reason: str | None
    skew: Skew | None

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for ``inspect --json`` and run-table headers)."""
        out: dict[str, Any] = {"requested": self.requested, "used": self.used, "reason": self.reason}
        sk = self.skew.as_dict() if self.skew else {"n": 0, "median_ns": None, "max_abs_ns": None}
        out.update({"skew_median_ns": sk["median_ns"], "skew_max_abs_ns": sk["max_abs_ns"], "skew_n": sk["n"]})
        return out


def choose_times(
    topic: str,
    log_ns: IntArray,
    header_ns: IntArray | None,
    time_base: str,
) -> tuple[IntArray, TimeChoice]:
    """Pick the time stamps of one topic.

    Args:
        topic: topic name (for the report).
        log_ns: (N,) log times (ns).
        header_ns: (N,) header stamps (ns), or None when the type has no header. Messages
            whose stamp could not be read are given as ``-1``.
        time_base: requested base, ``header`` or ``log``.

    Returns:
        (times_ns, choice): header stamps when requested and every stamp is set (non-zero);
        otherwise log times, with the reason in ``choice.reason``.
    """
    check_time_base(time_base)
    log = np.asarray(log_ns, dtype=np.int64)
    if header_ns is None:
        reason = "no header: log time used" if time_base == "header" else None
        return log, TimeChoice(topic, time_base, "log", reason, None)
    hdr = np.asarray(header_ns, dtype=np.int64)
    valid = hdr > 0
    skew = measure_skew(log[valid], hdr[valid])
    if time_base == "log":
        return log, TimeChoice(topic, time_base, "log", None, skew)
    if not valid.any():
        return log, TimeChoice(topic, time_base, "log", "header stamps all zero: log time used", None)
    if not valid.all():
        bad = int((~valid).sum())
        reason = f"{bad} of {hdr.size} header stamps are zero: log time used for the whole topic"
        return log, TimeChoice(topic, time_base, "log", reason, skew)
    return hdr, TimeChoice(topic, time_base, "header", None, skew)


#: A stamp further than this from where its neighbours put it is a clock error, whatever the rate (s).
CLOCK_JUMP_MIN_S = 1.0
#: ... or further than this many median periods of the topic.
CLOCK_JUMP_PERIODS = 10.0


def clock_outliers(topic: str, log_ns: IntArray, times_ns: IntArray, used: str) -> tuple[NDArray[np.bool_], str | None]:
    """Samples whose time cannot be right, and a one-line ``clock:`` note (None when all are fine).

    A message's log time is when the recorder received it; its chosen time (``used``: header
    stamp or log time) must stay near it and near its neighbours. Bad: (a) a header stamp whose
    offset from its log time differs from the topic's median offset by more than the bound; (b)
    any time further than the bound from the median of its 4 nearest neighbours in log order (an
    isolated jump that comes back, or a lone first/last sample far from the rest: a flipped bit,
    a corrupted record). The bound is
    ``max(CLOCK_JUMP_MIN_S, CLOCK_JUMP_PERIODS x median period)``: a real pause in the data moves
    every later sample together and is a gap, not a jump.
    """
    t = np.asarray(times_ns, dtype=np.int64)
    log = np.asarray(log_ns, dtype=np.int64)
    n = t.size
    bad = np.zeros(n, dtype=bool)
    if n < 3:
        return bad, None
    order = np.argsort(log, kind="stable")
    steps = np.diff(log[order])
    period = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 0.0
    bound = max(CLOCK_JUMP_MIN_S * 1e9, CLOCK_JUMP_PERIODS * period)
    if used == "header":
        off = (t - log).astype(np.float64)
        bad |= np.abs(off - np.median(off)) > bound
    ts = t[order].astype(np.float64)
    k = 2  # the median of up to 2 neighbours on each side, the sample itself left out
    # The median of each sample's 4 neighbours (fewer at the ends), exactly as np.nanmedian
    # computes it (the mean of the two middle values), without building the windows: the two
    # middle values of 4 are max(min(a, b), min(c, d)) and min(max(a, b), max(c, d)).
    med = np.empty(n)
    if n > 2 * k:
        a, b, c, d = ts[: n - 4], ts[1 : n - 3], ts[3 : n - 1], ts[4:]
        med[k : n - k] = (np.maximum(np.minimum(a, b), np.minimum(c, d)) + np.minimum(np.maximum(a, b), np.maximum(c, d))) / 2
    ends = np.r_[0 : min(k, n), max(n - k, min(k, n)) : n]
    padded = np.concatenate([np.full(k, np.nan), ts, np.full(k, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * k + 1)[ends].copy()
    windows[:, k] = np.nan
    med[ends] = np.nanmedian(windows, axis=1)
    iso = np.abs(ts - med) > bound
    bad[order[iso]] = True
    if not bad.any():
        return bad, None
    worst = float(np.max(np.abs(t[bad] - np.median(t[~bad])))) * 1e-9 if (~bad).any() else float("nan")
    note = (f"clock: {topic}: {int(bad.sum())} of {n} samples with an impossible {used} time (off by up to "
            f"{worst:.3g} s, bound {bound * 1e-9:.3g} s) dropped")  # fmt: skip
    return bad, note
