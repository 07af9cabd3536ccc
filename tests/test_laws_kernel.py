"""The compiled per-pair laws (dsec_replay/physics/laws_kernel.py) against the numpy path.

Reference: :func:`dsec_replay.recompute._pair_laws` (numpy, the physics/* law functions on (P, N)
arrays). Cases: the fixtures' recorded runs, random motion of the default model with the edge
cases built in (penetration, a still robot, motion away, pairs not monitored or not closable, the
damping power of a recorded controller for some pairs, both triggers, a fixed clip), and the
errors the numpy path raises.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dsec_replay.critical_points import HumanTrack, PairGeometry, pair_geometry
from dsec_replay.errors import PhysicsError
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.recompute import _compiled_laws, _pair_laws

MODEL = RobotModel.default()
BODY = load_body_model()
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
VARIANTS = [{}, {"trigger": "paper"}, {"dsec_d_max_nspm": 40.0}, {"exclude_pairs": ("*~chest",)}]


def _assert_equal_to_reference(geo: PairGeometry, t_s: np.ndarray, params: LawParams, dt_s: float,
                               p_damp: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    ref, mon_ref = _pair_laws(geo, t_s, BODY, params, dt_s, MODEL.total_mass_kg, p_damp)
    got, mon = _compiled_laws(geo, t_s, BODY, params, dt_s, MODEL.total_mass_kg, p_damp)
    assert mon == mon_ref and list(got) == list(ref)
    for col, values in ref.items():
        assert got[col].dtype == values.dtype and got[col].shape == values.shape, col
        if values.dtype == bool:
            np.testing.assert_array_equal(got[col], values, err_msg=col)
        else:
            assert np.isfinite(got[col]).all(), col
            # 1e-10: LLVM may fuse a*b+c and vectorize where numpy rounds each step; on an AVX-512
            # machine 3 of 158 910 DSEC damping values of the fixtures came out 1.3e-11 apart (a
            # few ulp through the law's ratios); a wrong law term differs by far more than this
            np.testing.assert_allclose(got[col], values, rtol=1e-10, atol=1e-300, err_msg=col)
    return got


def _random_geometry(seed: int, n: int) -> tuple[PairGeometry, np.ndarray]:
    """The default model's primitives against a hand and a chest moving at random; the robot
    still over a stretch, the hand inside the robot's reach over another (penetration)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (n, MODEL.nv))
    q[:, :2] = rng.uniform(-0.3, 0.3, (n, 2))
    v = rng.normal(0.0, 0.6, (n, MODEL.nv))
    v[n // 4 : n // 3] = 0.0  # a still robot: no speed to damp
    v[n // 3 : n // 3 + 10] *= 1e-4
    kin = MODEL.kinematics(q)
    hand = rng.uniform(-1.0, 1.0, (n, 3)) + np.array([0.6, 0.0, 0.8])
    _, pos = MODEL.link_placement(kin, MODEL.link_names[-1])
    hand[n // 2 : n // 2 + 20] = pos[n // 2 : n // 2 + 20]  # on the last link: penetration
    chest = np.cumsum(rng.normal(0.0, 0.01, (n, 3)), axis=0) + np.array([0.8, 0.2, 1.1])
    humans = {
        "right_hand": HumanTrack(BodyPart("right_hand", "hand", 0.04), hand),
        "chest": HumanTrack(BodyPart("chest", "chest", 0.15), chest, chest + np.array([0.0, 0.0, 0.3])),
    }
    geo = pair_geometry(MODEL, kin, default_primitives(), humans, v)
    t_s = np.cumsum(rng.uniform(0.0015, 0.0025, n))  # irregular stamps
    return geo, t_s - t_s[0]


@pytest.mark.parametrize("changes", VARIANTS)
def test_random_motion_equals_the_numpy_path(changes: dict[str, object]) -> None:
    geo, t_s = _random_geometry(3, 600)
    params = LawParams().resolve(MODEL.total_mass_kg).with_changes(**changes)
    got = _assert_equal_to_reference(geo, t_s, params, 0.002)
    assert (geo.distance_m < 0.0).any() and not geo.closable.all()  # the edge cases are there
    assert got["d_dsec_nspm"].max() > 0.0 and (~got["dsec_feasible"]).any() and got["hazardous"].any()


def test_recorded_damping_power_equals_the_numpy_path() -> None:
    geo, t_s = _random_geometry(4, 300)
    params = LawParams().resolve(MODEL.total_mass_kg)
    rng = np.random.default_rng(0)
    p_damp = {name: rng.uniform(0.0, 5.0, len(t_s)) for name in geo.names[::3]}
    _assert_equal_to_reference(geo, t_s, params, 0.002, p_damp)


@pytest.mark.parametrize("name", ["guidance_dsec_t000.mcap", "ee_hand_dsec_t000.bag"])
def test_fixtures_equal_the_numpy_path(name: str) -> None:
    from dsec_replay import analysis as A
    from dsec_replay import loading as L
    from dsec_replay import run_inputs as RI
    from dsec_replay.recompute import sample_period_s

    options = A.AnalyzeOptions(counterfactual=False, rerun=False)
    run = L.load_run(FIXTURES / name, options)
    frame = run.run_table.frame
    humans = RI.body_part_tracks(frame, run.run_table, options, run.body_model)
    q, v = RI.coordinates(frame, run.model)
    geo = pair_geometry(run.model, run.model.kinematics(q), run.primitives, humans, v)
    t = frame.index.to_numpy()
    params = options.law.resolve(run.model.total_mass_kg)
    for changes in VARIANTS[:3]:
        _assert_equal_to_reference(geo, (t - t[0]) * 1e-9, params.with_changes(**changes), sample_period_s(t))


def test_the_numpy_paths_errors() -> None:
    geo, t_s = _random_geometry(5, 50)
    params = LawParams().resolve(MODEL.total_mass_kg)
    bad_inv = geo.inverse_mass_per_kg.copy()
    bad_inv[2, 7] = np.nan
    cases = [
        (replace(geo, inverse_mass_per_kg=bad_inv), params, 0.002, "inverse effective mass"),
        (geo, params, 0.0, "control period"),
    ]
    for g, p, dt_s, match in cases:
        for laws in (_pair_laws, _compiled_laws):
            with pytest.raises(PhysicsError, match=match), np.errstate(divide="ignore"):
                laws(g, t_s, BODY, p, dt_s, MODEL.total_mass_kg, None)


def test_bec_speed_given_as_twice_the_kinetic_energy_is_exact() -> None:
    """The recompute passes BEC's mass-weighted qdot^T M qdot as 2 KE: the same numbers."""
    from dsec_replay.physics import damping, energy

    rng = np.random.default_rng(6)
    n = 500
    kin = MODEL.kinematics(rng.uniform(-1.5, 1.5, (n, MODEL.nv)))
    v = rng.normal(0.0, 0.4, (n, MODEL.nv))
    v[100:120] = 0.0
    ke = energy.kinetic_energy_j(kin.mass_matrix, v)
    np.testing.assert_array_equal(2.0 * ke, damping.bec_speed_sq(v, kin.mass_matrix, "mass"))
    args = (rng.normal(0.0, 5.0, n), ke, np.full(n, 2.0), np.zeros(n), v, 0.002)
    plain = damping.bec_damping(*args, mass_matrix=kin.mass_matrix, weighting="mass")
    given = damping.bec_damping(*args, mass_matrix=kin.mass_matrix, weighting="mass", speed_sq=2.0 * ke)
    for field in ("damping", "active", "feasible", "required"):
        np.testing.assert_array_equal(getattr(given, field), getattr(plain, field))
