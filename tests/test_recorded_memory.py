"""The recorded source's memory savings keep its numbers (issue 11 goal 3, stop 12).

* :func:`dsec_replay.controller_state.residual_stats` gives numpy's own numbers (``np.corrcoef``,
  ``np.median``, the rms and max of the difference) bit for bit, with fewer temporaries;
* :func:`dsec_replay.recompute.label_codes` equals ``pd.factorize`` whenever it takes the
  categorical shortcut, and falls back to it otherwise;
* :func:`dsec_replay.io.runtable.consolidated` is ``frame.copy()`` with the controller arrays in
  blocks of their own, so that a table :meth:`RunTable.without_controller_arrays` lets their
  memory go once the full table is dropped (measured with tracemalloc, which numpy reports its
  buffers to), and the full table is left as it was.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pandas as pd
import pytest

from dsec_replay.controller_state import residual_stats as _residual_stats
from dsec_replay.io.runtable import RunTable, consolidated
from dsec_replay.recompute import label_codes


def _numpy_stats(r: np.ndarray, o: np.ndarray) -> dict[str, object]:
    d = o - r
    corr = float(np.corrcoef(r, o)[0, 1]) if r.size > 2 and np.std(r) > 0 and np.std(o) > 0 else None
    return {"samples": int(r.size), "rms": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d))),
            "median_recorded": float(np.median(r)), "median_recomputed": float(np.median(o)),
            "correlation": corr}  # fmt: skip


@pytest.mark.parametrize("n", [2, 3, 10, 999, 100_001])
def test_residual_stats_are_numpys_bit_for_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    r = rng.normal(size=n) * 3.0 + 1.0
    o = 0.9 * r + rng.normal(size=n) * 0.2 - 0.1
    assert _residual_stats(np.vstack([r, o])) == _numpy_stats(r, o)


def test_residual_stats_of_a_constant_series_have_no_correlation() -> None:
    r = np.zeros(50)
    o = np.linspace(0.0, 1.0, 50)
    got = _residual_stats(np.vstack([r, o]))
    assert got == _numpy_stats(r, o) and got["correlation"] is None


def _blocks(names: list[str], n: int) -> pd.Series:
    return pd.Series(pd.Categorical(np.repeat(names, n), categories=names))


@pytest.mark.parametrize(
    "column",
    [
        _blocks(["a~x", "b~y", "c~z"], 4),  # the pairs table's layout: the shortcut
        pd.Series(pd.Categorical(["b", "b", "a", "a"], categories=["a", "b"])),  # categories out of order
        pd.Series(pd.Categorical(["a", "a"], categories=["a", "b"])),  # an unused category
        pd.Series(pd.Categorical(["a", None, "b"], categories=["a", "b"])),  # a missing label
        pd.Series(["q", "q", "p", "q"]),  # not categorical
        pd.Series(pd.Categorical([], categories=["a"])),  # empty
    ],
)
def test_label_codes_equal_factorize(column: pd.Series) -> None:
    codes, names = label_codes(column)
    ref_codes, ref_names = pd.factorize(column, sort=False)
    np.testing.assert_array_equal(np.asarray(codes, dtype=np.int64), ref_codes)
    assert [str(x) for x in names] == [str(x) for x in ref_names]


def _frame(n: int = 20_000, pairs: int = 30) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    data: dict[str, object] = {"q_a": rng.normal(size=n), "ctrl_bec_bound_j": rng.normal(size=n)}
    for fld in ("energy_j", "damping_nspm"):
        for i in range(pairs):
            data[f"ctrl_{fld}_{i}"] = rng.normal(size=n)
    data["wrench_fx"] = rng.normal(size=n)
    data["gap_controller_state"] = np.zeros(n, dtype=bool)
    return pd.DataFrame(data, index=pd.Index(np.arange(n, dtype=np.int64), name="time_ns"))


def test_consolidated_is_the_same_frame_with_the_arrays_apart() -> None:
    frame = _frame()
    out = consolidated(frame)
    pd.testing.assert_frame_equal(out, frame)
    arrays = {c for c in frame.columns if c.startswith(("ctrl_energy_j_", "ctrl_damping_nspm_"))}
    for block in out._mgr.blocks:  # each block holds only array columns or only others
        names = {out.columns[i] for i in block.mgr_locs.as_array}
        assert names <= arrays or not (names & arrays)


def test_release_gives_the_arrays_memory_back() -> None:
    frame = _frame()
    header = {"streams": {"controller_state": {}}, "controller_labels": {"pairs": [f"p{i}" for i in range(30)]}}
    expected = frame[["q_a", "ctrl_bec_bound_j", "wrench_fx", "gap_controller_state"]].copy()
    tracemalloc.start()
    rt = RunTable(consolidated(frame), header)
    del frame
    kept = rt.frame["q_a"].to_numpy()  # a view the analysis holds (as its coordinates were)
    before = tracemalloc.get_traced_memory()[0]
    state = rt.controller_state("energy_j")
    np.testing.assert_array_equal(state["p3"], rt.frame["ctrl_energy_j_3"].to_numpy())
    lean = rt.without_controller_arrays()
    assert rt.controller_state("energy_j").keys() == state.keys()  # the full table is left whole
    del rt
    freed = before - tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    arrays_bytes = 60 * 20_000 * 8
    assert freed > 0.9 * arrays_bytes - 30 * 20_000 * 8, f"freed {freed / 1e6:.1f} MB of {arrays_bytes / 1e6:.1f} MB"
    pd.testing.assert_frame_equal(lean.frame, expected)
    np.testing.assert_array_equal(kept, expected["q_a"].to_numpy())  # the view still reads its values
    with pytest.raises(KeyError, match="released"):
        lean.controller_state("energy_j")
