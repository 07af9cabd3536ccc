"""The speed-ups of ``analyze`` keep its numbers: structural checks, never timed (issue 11, goal 2).

* the pairs table is built once from the pair blocks: it equals the concatenation of per-pair
  frames with the closest-of-link rule applied by a pandas groupby (the former implementation,
  kept here as the independent reference);
* the controller state is applied by pair codes: equal to the former per-pair ``iloc`` version;
* the recorded run's kinematics are computed once and reused (the sensitivity shifts, the task,
  the motion metrics); the sensitivity computed in a forked child equals the inline one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from dsec_replay import analysis as A
from dsec_replay import loading as L
from dsec_replay import run_inputs as RI
from dsec_replay import sensitivity as S
from dsec_replay.critical_points import CriticalPair
from dsec_replay.errors import InputError
from dsec_replay.model.robot import Kinematics, RobotModel
from dsec_replay.overlap import Forked
from dsec_replay.physics import damping, energy, impact
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.physics.params import LawParams
from dsec_replay.recompute import (
    STATE_COLUMNS,
    Recomputed,
    apply_controller_state,
    recompute,
)

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"


@pytest.fixture(scope="module")
def run() -> dict[str, Any]:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    options = A.AnalyzeOptions(counterfactual=False, rerun=False)
    loaded = L.load_run(FIXTURE, options)
    frame = loaded.run_table.frame
    law = options.law.resolve(loaded.model.total_mass_kg)
    humans = RI.body_part_tracks(frame, loaded.run_table, options, loaded.body_model)
    q, v = RI.coordinates(frame, loaded.model)
    return {"loaded": loaded, "options": options, "law": law, "humans": humans, "q": q, "v": v,
            "t": frame.index.to_numpy()}  # fmt: skip


def _recompute(run: dict[str, Any], **kw: Any) -> Recomputed:
    lr = run["loaded"]
    return recompute(lr.model, run["t"], run["q"], run["v"], lr.primitives, run["humans"], lr.body_model, run["law"],
                     **kw)  # fmt: skip


def _reference_pair_frame(
    pair: CriticalPair,
    time_ns: np.ndarray,
    t_s: np.ndarray,
    velocities: np.ndarray,
    body: BodyModel,
    params: LawParams,
    dt_s: float,
    kin: Kinematics,
    total_mass_kg: float,
    p_damp_w: np.ndarray | None,
) -> dict[str, object]:
    """The pairs-table columns of one pair (scalars for the per-pair constants): the former numpy
    implementation on :func:`critical_pairs` (LU solve per pair), kept as the reference of the
    compiled path."""
    pts = pair.points
    region = body.region(pair.part.region)
    bound_params = params.bound_for(region)

    v_point = np.einsum("nkv,nv->nk", pair.jacobian, velocities)  # m/s
    v_proj = energy.projected_speed_mps(v_point, pts.direction)
    v_human = energy.time_derivative(pts.human_point_m, t_s)
    v_rel = np.einsum("nk,nk->n", v_point - v_human, pts.direction)
    inv_mass = RobotModel.inverse_directional_mass(kin, pair.jacobian, pts.direction)
    # one robot mass for E_j, F_imp and the Danger Index: m_eff capped at the robot's total mass,
    # so that E_j -> 0 as v_proj -> 0 in every direction and no mass is infinite
    inv_capped = impact.capped_inverse_mass_per_kg(inv_mass, total_mass_kg)
    m_eff = 1.0 / inv_capped
    e_j = energy.directional_energy_j(v_proj, inv_capped)
    bound = energy.energy_bound_j(pts.distance_m, bound_params)
    d_rate = energy.time_derivative(pts.distance_m, t_s)
    bound_rate = energy.energy_bound_rate_jps(pts.distance_m, d_rate, bound_params)
    p_ext = damping.estimate_p_ext_w(energy.time_derivative(e_j, t_s), p_damp_w)
    law = damping.dsec_damping(
        p_ext,
        e_j,
        bound,
        bound_rate,
        v_proj,
        dt_s,
        trigger=params.trigger,
        d_max_nspm=(
            damping.stable_dsec_d_max_nspm(inv_capped, dt_s) if params.dsec_d_max_nspm is None else params.dsec_d_max_nspm
        ),
        v_eps_mps=params.v_eps_mps,
    )
    monitored = params.monitors(pair.primitive.name, pair.primitive.link, pair.part.name)
    acts = pair.closable & monitored
    d = np.where(acts, law.damping, 0.0)
    f_imp = impact.impact_force_from_inverse_mass_n(v_rel, region.k_n_per_m, region.m_h_kg, inv_capped)
    di = impact.danger_index_j(f_imp, region.k_n_per_m, region.m_h_kg, inv_capped)
    threshold = impact.danger_threshold_j(region.transient_force_limit_n(), region.k_n_per_m, region.m_h_kg, inv_capped)
    return {
        "time_ns": time_ns,
        "pair": pair.name,
        "robot_link": pair.primitive.link,
        "primitive": pair.primitive.name,
        "body_part": pair.part.name,
        "body_region": region.id,
        "px": pts.robot_point_m[:, 0],
        "py": pts.robot_point_m[:, 1],
        "pz": pts.robot_point_m[:, 2],
        "hx": pts.human_point_m[:, 0],
        "hy": pts.human_point_m[:, 1],
        "hz": pts.human_point_m[:, 2],
        "rx": pts.direction[:, 0],
        "ry": pts.direction[:, 1],
        "rz": pts.direction[:, 2],
        "distance_m": pts.distance_m,
        "v_proj_mps": v_proj,
        "v_tan_mps": np.linalg.norm(v_point - v_proj[:, None] * pts.direction, axis=1),
        "v_rel_mps": v_rel,
        "m_eff_kg": m_eff,
        "m_eff_capped": inv_mass < inv_capped,
        "energy_j": e_j,
        "energy_bound_j": bound,
        "energy_bound_rate_jps": bound_rate,
        "p_ext_w": p_ext,
        "p_damp_w": d * v_proj**2,
        "d_dsec_nspm": d,
        "binding": d > 0.0,
        "dsec_feasible": law.feasible | ~acts,
        "monitored": monitored,
        "closable": pair.closable,
        "controller_state": "recomputed",
        "f_imp_n": f_imp,
        "danger_index_j": di,
        "danger_threshold_j": threshold,
        "hazardous": impact.hazardous(di, threshold),
        "direction_fallback": pts.degenerate,
    }


def _reference_closest_of_link(pairs: pd.DataFrame) -> np.ndarray:
    """The former rule by pandas: per (time, link, body part) the first row at the minimum distance."""
    keys = [pairs["time_ns"], pairs["robot_link"], pairs["body_part"]]
    best = pairs.groupby(keys, sort=False)["distance_m"].transform("min").to_numpy()
    winner = pairs["distance_m"].to_numpy() <= best
    first = ~pd.DataFrame({"t": pairs["time_ns"], "l": pairs["robot_link"], "b": pairs["body_part"], "w": winner})[
        winner
    ].duplicated(["t", "l", "b"])
    out = np.zeros(len(pairs), dtype=bool)
    out[np.flatnonzero(winner)[first.to_numpy()]] = True
    return out


def test_pairs_table_equals_the_per_pair_concatenation(run: dict[str, Any]) -> None:
    from dsec_replay.critical_points import critical_pairs

    lr, law = run["loaded"], run["law"]
    t = run["t"]
    kin = lr.model.kinematics(run["q"])
    t_s = (t - t[0]) * 1e-9
    dt_s = float(np.median(np.diff(t))) * 1e-9
    blocks = [
        pd.DataFrame({k: (np.full(len(t), v) if np.isscalar(v) else v) for k, v in
                      _reference_pair_frame(p, t, t_s, run["v"], lr.body_model, law, dt_s, kin, lr.model.total_mass_kg, None).items()})
        for p in critical_pairs(lr.model, kin, lr.primitives, run["humans"])
    ]  # fmt: skip
    ref = pd.concat(blocks, ignore_index=True)
    keep = _reference_closest_of_link(ref)
    d = np.where(keep, ref["d_dsec_nspm"].to_numpy(), 0.0)
    ref["d_dsec_nspm"], ref["binding"], ref["p_damp_w"] = d, d > 0.0, d * ref["v_proj_mps"].to_numpy() ** 2
    got = _recompute(run).pairs
    ref.insert(1, "source", "recorded")
    # the compiled geometry and one Cholesky per sample against numpy's per-pair path: rounding only
    # (backward differences of E_j and of the distance amplify it to ~1e-10 relative)
    labels = [c for c in got.columns if isinstance(got[c].dtype, pd.CategoricalDtype)]
    assert set(labels) == {"source", "pair", "robot_link", "primitive", "body_part", "body_region", "controller_state"}
    got = got.astype({c: ref[c].dtype for c in labels})  # the reference's label columns are strings
    pd.testing.assert_frame_equal(got, ref[got.columns], check_exact=False, rtol=1e-8, atol=1e-10)
    assert keep.sum() < len(ref)  # the rule did pick: some links carry several primitives


def test_given_kinematics_give_the_same_tables(run: dict[str, Any]) -> None:
    lr = run["loaded"]
    kin = lr.model.kinematics(run["q"])
    a, b = _recompute(run), _recompute(run, kin=kin)
    pd.testing.assert_frame_equal(a.pairs, b.pairs, check_exact=True)
    pd.testing.assert_frame_equal(a.robot, b.robot, check_exact=True)
    assert b.kin is kin
    short = lr.model.kinematics(run["q"][:5])
    with pytest.raises(InputError, match="kinematics of 5 samples"):
        _recompute(run, kin=short)


def _reference_apply(pairs: pd.DataFrame, state: dict[str, dict[str, np.ndarray]], kind: str) -> pd.DataFrame:
    """The former per-pair, per-column ``iloc`` implementation."""
    out = pairs.copy()
    for name, cols in state.items():
        rows = np.flatnonzero(out["pair"].to_numpy() == name)
        if not rows.size:
            continue
        replaced = np.zeros(rows.size, dtype=bool)
        for col, values in cols.items():
            vals = np.asarray(values, dtype=float)
            ok = np.isfinite(vals)
            current = out[col].to_numpy()[rows].copy()
            if current.dtype == bool:
                current[ok] = vals[ok] > 0.5
            else:
                current = current.astype(float)
                current[ok] = vals[ok]
            out.iloc[rows, out.columns.get_loc(col)] = current
            replaced |= ok
        if "d_dsec_nspm" in cols and "binding" not in cols:
            out.iloc[rows, out.columns.get_loc("binding")] = out["d_dsec_nspm"].to_numpy()[rows] > 0.0
        if "d_dsec_nspm" in cols and "p_damp_w" not in cols:
            d, v = out["d_dsec_nspm"].to_numpy()[rows], out["v_proj_mps"].to_numpy()[rows]
            out.iloc[rows, out.columns.get_loc("p_damp_w")] = d * v**2
        ks = out["controller_state"].to_numpy()[rows].astype(object)
        ks[replaced] = kind
        out.iloc[rows, out.columns.get_loc("controller_state")] = ks
    return out


def test_controller_state_by_pair_codes_equals_the_reference(run: dict[str, Any]) -> None:
    pairs = _recompute(run).pairs
    names = list(pairs["pair"].unique())
    n = int((pairs["pair"] == names[0]).sum())
    rng = np.random.default_rng(7)
    state: dict[str, dict[str, np.ndarray]] = {}
    for i, name in enumerate(names[:6]):
        cols = list(STATE_COLUMNS) if i == 0 else ["d_dsec_nspm"] if i % 2 else ["energy_j", "binding", "p_damp_w"]
        state[name] = {}
        for c in cols:
            vals = rng.uniform(0.0, 3.0, n)
            vals[rng.random(n) < 0.3] = np.nan  # NaN keeps the re-derived value
            state[name][c] = vals
    state["no such pair"] = {"energy_j": np.zeros(n)}
    before = pairs.copy()
    got = apply_controller_state(pairs, state, "simulated")
    pd.testing.assert_frame_equal(got, _reference_apply(pairs, state, "simulated"), check_exact=True)
    pd.testing.assert_frame_equal(pairs, before, check_exact=True)  # the input is left as it was
    assert (got["controller_state"] == "simulated").any() and got["controller_state"].dtype == pairs["controller_state"].dtype


def test_state_given_to_recompute_equals_applying_it_to_the_table(run: dict[str, Any]) -> None:
    pairs = _recompute(run).pairs
    names = list(pairs["pair"].unique())
    n = int((pairs["pair"] == names[0]).sum())
    rng = np.random.default_rng(3)
    state = {names[1]: {"d_dsec_nspm": rng.uniform(0.0, 2.0, n)},
             names[4]: {c: rng.uniform(0.0, 2.0, n) for c in STATE_COLUMNS}}  # fmt: skip
    state[names[1]]["d_dsec_nspm"][::3] = np.nan
    applied = apply_controller_state(pairs, state, "simulated")
    given = _recompute(run, state=state, state_kind="simulated").pairs
    pd.testing.assert_frame_equal(given, applied, check_exact=True)
    with pytest.raises(InputError, match="unknown controller-state column"):
        _recompute(run, state={names[0]: {"f_imp_n": np.zeros(n)}})


def test_recorded_kinematics_computed_once(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    original = RobotModel.kinematics

    def counted(self: RobotModel, coords: Any) -> Any:
        calls.append(len(np.atleast_2d(coords)))
        return original(self, coords)

    monkeypatch.setattr(RobotModel, "kinematics", counted)
    A.analyze_recording(FIXTURE, A.AnalyzeOptions(counterfactual=False, rerun=False, sensitivity=True))
    n = len(L.load_run(FIXTURE, A.AnalyzeOptions()).run_table.frame)
    # the recorded run's samples: once for the recompute, reused by the six sensitivity shifts,
    # the task, the guiding rule and the motion metrics (the figures draw the analysis' ee path)
    assert calls.count(n) == 1, calls


def test_sensitivity_in_a_forked_child_equals_inline(run: dict[str, Any]) -> None:
    lr, options, law, humans = run["loaded"], run["options"], run["law"], run["humans"]
    nominal = A.analyze_recording(FIXTURE, A.AnalyzeOptions(counterfactual=False, rerun=False, sensitivity=False))
    rec = nominal.metrics["sources"]["recorded"]
    inline = S.sensitivity(lr, options, humans, law, rec)
    forked = Forked(lambda: S.sensitivity(lr, options, humans, law, rec))
    assert forked.result() == inline and forked.where == "child"
    # the six shifts in two halves (a child each, as analyze does during the replays)
    halves = [Forked(lambda axes=axes: S.shift_headlines(lr, humans, law, (), None, axes))
              for axes in (S.SENSITIVITY_AXES[3:], S.SENSITIVITY_AXES[:3])]  # fmt: skip
    shifts = {k: h for job in halves for k, h in job.result().items()}
    assert S.sensitivity(lr, options, humans, law, rec, shifts=shifts) == inline


def test_forked_falls_back_to_the_parent() -> None:
    def boom() -> int:
        raise ValueError("x")

    f = Forked(boom)
    with pytest.raises(ValueError, match="x"):  # the child failed: the parent computes, and raises as inline
        f.result()
    off = Forked(lambda: 42, enabled=False)
    assert off.result() == 42 and off.where == "parent"
    cancelled = Forked(lambda: 1)
    cancelled.cancel()
    assert cancelled.result() == 1 and cancelled.where == "parent"


def test_forked_values_cross_the_pipe_out_of_band() -> None:
    """A child's value (a frame with float, int, bool and categorical columns, a non-contiguous
    array, nested objects; 8 MB or more, past the pipe's buffer) arrives equal and writable; a
    child that dies halfway through its arrays is a failure, computed again here."""
    rng = np.random.default_rng(0)
    frame = pd.DataFrame({"x": rng.normal(size=300_000), "n": np.arange(300_000), "b": rng.normal(size=300_000) > 0,
                          "pair": pd.Categorical(rng.choice(["a~b", "c~d"], 300_000))})  # fmt: skip
    strided = rng.normal(size=(400, 300))[:, ::3]
    value = {"frame": frame, "strided": strided, "meta": [1, "two", None]}
    job = Forked(lambda: value)
    got = job.result()
    assert job.where == "child"
    pd.testing.assert_frame_equal(got["frame"], frame, check_exact=True)
    np.testing.assert_array_equal(got["strided"], strided)
    assert got["meta"] == [1, "two", None]
    got["frame"].iloc[0, 0] = 1.0  # writable memory, not the pipe's read-only bytes

    parent = os.getpid()

    def dies_halfway() -> Any:  # in the child: the arrays' header sent, then the child is gone
        if os.getpid() == parent:  # the parent's own computation after the failure
            return value
        import dsec_replay.overlap as ov

        real_write = os.write

        def cut(fd: int, data: Any) -> int:
            real_write(fd, bytes(data[:1000]))
            os._exit(0)

        ov.os.write = cut  # type: ignore[assignment]
        return value

    job = Forked(dies_halfway)
    again = job.result()  # the parent computes it
    assert job.where == "parent"
    pd.testing.assert_frame_equal(again["frame"], frame, check_exact=True)


class _Unloadable:
    """A value that pickles but cannot be unpickled (its reconstruction raises)."""

    def __reduce__(self) -> tuple[Any, tuple[()]]:
        return (_refuse, ())


def _refuse() -> None:
    raise AttributeError("no such class here any more")


def test_forked_value_that_cannot_be_read_back_is_computed_here() -> None:
    """A child's value that fails to unpickle (not an EOF: the child sent it whole) is computed
    in the parent, as a dead child's is; the child is stopped, not waited on mid-pipe."""
    here = os.getpid()
    job = Forked(lambda: ["big" * 100_000, _Unloadable()] if os.getpid() != here else "computed here")
    assert job.result() == "computed here"
    assert job.where == "parent"


def _reference_pinned(touch: pd.DataFrame) -> bool:
    """The former loop: per instant, any two rows of different links with opposing directions."""
    for _, grp in touch.groupby("time_ns"):
        r, links = grp[["rx", "ry", "rz"]].to_numpy(dtype=float), grp["robot_link"].to_numpy()
        for i in range(len(r)):
            for j in range(i + 1, len(r)):
                if links[i] != links[j] and float(r[i] @ r[j]) < 0.0:
                    return True
    return False


def test_pinned_by_instant_pairs_equals_the_loop() -> None:
    from dsec_replay.audit import _pinned

    rng = np.random.default_rng(0)
    verdicts = []
    for trial in range(600):
        n = int(rng.integers(0, 12))
        links = rng.choice(["arm_link", "ee_link", "base_link"], n) if trial % 3 else np.array(["ee_link"] * n)
        r = rng.normal(size=(n, 3))
        if trial % 2:  # mostly one direction, a few opposing rows
            r = np.abs(r) * np.where(rng.random((n, 1)) < 0.1, -1.0, 1.0)
        touch = pd.DataFrame({"time_ns": rng.integers(0, 4, n) * 10, "robot_link": links,
                              "rx": r[:, 0], "ry": r[:, 1], "rz": r[:, 2]})  # fmt: skip
        verdicts.append(_pinned(touch))
        assert verdicts[-1] == _reference_pinned(touch), trial
    assert any(verdicts) and not all(verdicts)


def test_pair_groups_are_the_groupby_groups(run: dict[str, Any]) -> None:
    from dsec_replay.metrics.blocks import pair_groups

    pairs = _recompute(run).pairs
    blocks = pair_groups(pairs)  # slices of the pair blocks
    reference = {str(k): g for k, g in pairs.groupby("pair", sort=False)}
    assert list(blocks) == list(reference)
    for name, g in reference.items():
        pd.testing.assert_frame_equal(blocks[name], g, check_exact=True)
    shuffled = pairs.sample(frac=1.0, random_state=0)  # not in blocks: the groupby's groups
    again = pair_groups(shuffled)
    assert set(again) == set(reference)
    for name, g in shuffled.groupby("pair", sort=False):
        pd.testing.assert_frame_equal(again[str(name)], g, check_exact=True)
    assert pair_groups(pairs.iloc[:0]) == {}


def test_aligned_blocks_and_the_per_time_reductions(run: dict[str, Any]) -> None:
    """A recompute's table is pair blocks over one time vector: the per-instant maximum of a column
    from the (pairs, times) reshape equals pandas' groupby by time; any other layout is refused."""
    from dsec_replay.metrics.blocks import aligned_blocks, unique_times

    pairs = _recompute(run).pairs
    aligned = aligned_blocks(pairs)
    assert aligned is not None
    times, n_pairs = aligned
    assert n_pairs == pairs["pair"].nunique() and times.tolist() == sorted(set(pairs["time_ns"].tolist()))
    energy = pairs["energy_j"].to_numpy().copy()
    energy[::7] = np.nan  # NaN skipped, as the groupby's max
    by_time = pd.Series(energy).groupby(pairs["time_ns"].to_numpy()).max().sort_index()
    reshaped = np.fmax.reduce(energy.reshape(n_pairs, len(times)), axis=0)
    np.testing.assert_array_equal(reshaped, by_time.to_numpy())
    shuffled = pairs.sample(frac=1.0, random_state=0)
    assert aligned_blocks(shuffled) is None  # not in blocks
    for table in (pairs, shuffled, pairs.iloc[5:]):  # the blocks' times, else by a sort: np.unique's values
        assert unique_times(table).tolist() == np.unique(table["time_ns"].to_numpy()).tolist()
    assert aligned_blocks(pairs.iloc[1:]) is None  # unequal blocks
    assert aligned_blocks(pairs.iloc[:0]) is None


def test_import_meanwhile_and_running() -> None:
    import sys

    from dsec_replay.overlap import import_meanwhile

    job = Forked(lambda: 7)
    assert job.running or job.where == "parent"  # a child computes it (where forking works)
    assert job.result() == 7 and not job.running
    thread = import_meanwhile("colorsys")
    thread.join(10)
    assert "colorsys" in sys.modules
    missing = import_meanwhile("no_such_module_for_dsec_replay")
    missing.join(10)  # the error stays for the caller's own import
    assert not missing.is_alive() and "no_such_module_for_dsec_replay" not in sys.modules


def test_time_derivative_along_either_axis(run: dict[str, Any]) -> None:
    from dsec_replay.critical_points import pair_geometry
    from dsec_replay.physics.energy import time_derivative

    lr = run["loaded"]
    kin = lr.model.kinematics(run["q"])
    geo = pair_geometry(lr.model, kin, lr.primitives, run["humans"], run["v"])
    t = run["t"]
    t_s = (t - t[0]) * 1e-9
    # the derivative along the last axis is the one along the first of the transpose
    x = geo.distance_m
    np.testing.assert_array_equal(time_derivative(x, t_s, axis=-1), time_derivative(x.T, t_s).T)
