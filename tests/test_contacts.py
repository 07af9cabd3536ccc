"""One contact = one row: bounces merged per body part, in every source alike (metrics/contacts.py)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from dsec_replay.metrics.contacts import (
    MERGE_GAP_S,
    Evidence,
    contact_events,
    contact_mask,
    simulated_evidence,
)
from dsec_replay.metrics.phases import energy_by_phase
from dsec_replay.physics.body_model import load_body_model

T0 = 1_700_000_000_000_000_000
DT_NS = 1_000_000  # 1 kHz, the replays' grid


def _spell(t_s: np.ndarray, start_s: float, length_s: float, peak_n: float) -> np.ndarray:
    """A half-sine force bounce of ``length_s`` from ``start_s`` with peak ``peak_n`` (N)."""
    on = (t_s >= start_s) & (t_s < start_s + length_s)
    return np.where(on, peak_n * np.sin(np.pi * (t_s - start_s) / length_s) + 1e-3, 0.0)


def _pairs(forces: dict[str, tuple[str, np.ndarray]], t_s: np.ndarray) -> pd.DataFrame:
    rows = []
    for pair, (part, f) in forces.items():
        rows.append(pd.DataFrame({
            "time_ns": T0 + np.arange(len(t_s)) * DT_NS, "pair": pair, "robot_link": pair.split("~")[0],
            "body_part": part, "body_region": "hand" if "hand" in part else "chest",
            "distance_m": np.where(f > 0.0, -1e-3, 0.01), "v_rel_mps": 0.3, "f_imp_n": 80.0, "m_eff_kg": 2.0,
            "danger_index_j": 0.1,
        }))  # fmt: skip
    return pd.concat(rows, ignore_index=True)


@pytest.fixture
def grid() -> np.ndarray:
    return np.arange(1200) * DT_NS * 1e-9


def test_three_bounces_and_a_second_contact_are_two_rows(grid: np.ndarray) -> None:
    # three 8 ms bounces 0.03 s apart (start to start), then a second contact 0.5 s after the last
    f = _spell(grid, 0.20, 0.008, 100.0) + _spell(grid, 0.23, 0.008, 60.0) + _spell(grid, 0.26, 0.008, 120.0)
    f += _spell(grid, 0.768, 0.008, 50.0)
    pairs = _pairs({"ee_sphere~right_hand": ("right_hand", f)}, grid)
    ev = simulated_evidence(pairs, {"ee_sphere~right_hand": f})
    rows = contact_events(pairs, ev, load_body_model(), T0)
    assert [r["bounces"] for r in rows] == [3, 1]
    first, second = rows
    # the row spans all bounces; the first bounce's peak is the impact peak, the largest the peak
    assert first["start_s"] == pytest.approx(0.200, abs=1.5e-3) and first["end_s"] == pytest.approx(0.268, abs=1.5e-3)
    assert first["impact_peak_force_n"] == pytest.approx(100.0, rel=0.01)
    assert first["peak_force_n"] == pytest.approx(120.0, rel=0.01)
    assert second["start_s"] == pytest.approx(0.768, abs=1.5e-3) and second["peak_force_n"] == pytest.approx(50.0, rel=0.01)
    assert second["start_s"] - first["end_s"] > MERGE_GAP_S


def test_measured_evidence_merges_the_same_way(grid: np.ndarray) -> None:
    f = _spell(grid, 0.20, 0.008, 100.0) + _spell(grid, 0.23, 0.008, 60.0) + _spell(grid, 0.26, 0.008, 120.0)
    f += _spell(grid, 0.768, 0.008, 50.0)
    pairs = _pairs({"ee_sphere~right_hand": ("right_hand", f)}, grid)
    ev = Evidence({"ee_sphere~right_hand": f > 0.0}, {"ee_sphere~right_hand": f}, {"ee_sphere~right_hand": "measured"})
    rows = contact_events(pairs, ev, load_body_model(), T0)
    assert [(r["bounces"], r["force_kind"]) for r in rows] == [(3, "measured"), (1, "measured")]


def test_pairs_of_one_body_part_touching_together_are_one_contact(grid: np.ndarray) -> None:
    # two primitives at the elbow press the chest at once; the hand is touched separately
    a = _spell(grid, 0.300, 0.030, 150.0)
    b = _spell(grid, 0.305, 0.030, 100.0)
    h = _spell(grid, 0.310, 0.008, 40.0)
    forces = {"forearm_elbow_end~torso": ("torso", a), "upper_arm_elbow_end~torso": ("torso", b),
              "ee_sphere~right_hand": ("right_hand", h)}  # fmt: skip
    pairs = _pairs(forces, grid)
    ev = simulated_evidence(pairs, {p: f for p, (_, f) in forces.items()})
    rows = contact_events(pairs, ev, load_body_model(), T0)
    assert len(rows) == 2
    torso = next(r for r in rows if r["body_part"] == "torso")
    assert torso["pair"] == "forearm_elbow_end~torso"  # the first to touch
    assert torso["pairs"] == ["forearm_elbow_end~torso", "upper_arm_elbow_end~torso"]
    assert torso["bounces"] == 1
    # per contact point: the larger pair's peak; in total: the largest sum of the two half-sines
    assert torso["peak_force_n"] == pytest.approx(150.0, rel=0.01)
    s = np.arange(0.0, 0.035, 1e-4)
    both = 150.0 * np.sin(np.pi * np.clip(s, 0, 0.03) / 0.03) + 100.0 * np.sin(np.pi * np.clip(s - 0.005, 0, 0.03) / 0.03)
    assert torso["total_peak_force_n"] == pytest.approx(float(both.max()), rel=0.01)
    # the impact quantities of the row pair: F_T of the chest is 2 x its F_QS (ISO/TS 15066 A.3.2)
    chest = load_body_model().region("chest")
    assert torso["limits"]["f_t_n"] == pytest.approx(2.0 * chest.f_qs_n)
    assert torso["peak_over_f_t"] == pytest.approx(torso["peak_force_n"] / (2.0 * chest.f_qs_n))


def test_merge_gap_is_many_contact_half_periods_of_the_hand() -> None:
    hand = load_body_model().region("hand")
    mu = 1.0 / (1.0 / hand.m_h_kg + 1.0 / 1.9)  # the quick start's end-effector mass (kg)
    half_period_s = math.pi * math.sqrt(mu / hand.k_n_per_m)
    assert 0.007 < half_period_s < 0.009
    assert MERGE_GAP_S / half_period_s > 10.0


def test_contact_mask_equals_the_window_comparisons() -> None:
    """The running-sum mask on sorted times equals comparing every time with every window
    (overlapping, touching, outside the run, empty list), and so does the unsorted fallback."""
    rng = np.random.default_rng(3)
    t0 = 1_000_000_000
    for trial in range(200):
        times = np.unique(t0 + rng.integers(0, 5_000_000_000, int(rng.integers(1, 400))))
        events = []
        for _ in range(int(rng.integers(0, 12))):
            start = int(t0 + rng.integers(-1_000_000_000, 6_000_000_000))
            events.append({"start_ns": start, "end_s": (start - t0) * 1e-9 + float(rng.uniform(0.0, 0.5))})
        if trial % 4 == 0 and len(times) > 1:  # a window exactly on samples
            events.append({"start_ns": int(times[0]), "end_s": (int(times[-1]) - t0) * 1e-9})
        brute = np.zeros(len(times), dtype=bool)
        for e in events:
            brute |= (times >= e["start_ns"]) & (times <= t0 + round(e["end_s"] * 1e9))
        assert contact_mask(times, events, t0).tolist() == brute.tolist(), trial
        shuffled = rng.permutation(len(times))
        assert contact_mask(times[shuffled], events, t0).tolist() == brute[shuffled].tolist(), trial


def _phases_by_pandas(pairs: pd.DataFrame, in_contact: np.ndarray, first: int | None, dt_s: float, t0: int,
                      tol: float) -> dict[str, object]:  # fmt: skip
    """The phase split by pandas filters and nunique (the former implementation: the reference)."""

    def phase(rows: pd.DataFrame) -> dict[str, object]:
        if not len(rows):
            return {"max_energy_ratio": None, "pair": None, "time_s": None, "time_over_bound_s": 0.0, "samples": 0}
        ratio = rows["energy_j"].to_numpy() / rows["energy_bound_j"].to_numpy()
        k = int(np.argmax(ratio))
        return {"max_energy_ratio": float(ratio[k]), "pair": str(rows["pair"].iloc[k]),
                "time_s": (int(rows["time_ns"].iloc[k]) - t0) * 1e-9,
                "time_over_bound_s": float(rows.loc[ratio > 1.0 + tol, "time_ns"].nunique()) * dt_s,
                "samples": int(rows["time_ns"].nunique())}  # fmt: skip

    acts = pairs[pairs["monitored"] & pairs["closable"]]
    times = np.unique(pairs["time_ns"].to_numpy())
    contact_times = times[in_contact]
    t = acts["time_ns"].to_numpy()
    before = acts[t < first] if first is not None else acts
    during = acts[np.isin(t, contact_times)] if contact_times.size else acts.iloc[0:0]
    return {"tolerance": tol, "before_contact": phase(before), "in_contact": phase(during)}


def test_energy_by_phase_equals_the_pandas_filters() -> None:
    rng = np.random.default_rng(5)
    t0 = 2_000_000_000
    for trial in range(60):
        n, n_pairs = int(rng.integers(1, 80)), int(rng.integers(1, 5))
        grid = t0 + np.arange(n, dtype=np.int64) * 2_000_000
        pairs = pd.DataFrame({
            "time_ns": np.tile(grid, n_pairs), "pair": np.repeat([f"p{i}~hand" for i in range(n_pairs)], n),
            "energy_j": rng.uniform(0.0, 2.0, n * n_pairs), "energy_bound_j": rng.uniform(0.5, 1.5, n * n_pairs),
            "monitored": rng.random(n * n_pairs) < 0.8, "closable": rng.random(n * n_pairs) < 0.9,
        })  # fmt: skip
        pairs["pair"] = pairs["pair"].astype("category")
        in_contact = rng.random(n) < 0.3
        first = int(grid[int(rng.integers(0, n))]) if trial % 3 else None
        got = energy_by_phase(pairs, in_contact, first, 0.002, t0, tolerance=0.01)
        assert got == _phases_by_pandas(pairs, in_contact, first, 0.002, t0, 0.01), trial
