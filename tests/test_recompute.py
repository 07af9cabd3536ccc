"""The recompute pipeline on the default model, against independent Pinocchio computations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dsec_replay.critical_points import HumanTrack
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics import damping
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.recompute import PAIR_COLUMNS, recompute

ARM_HOME = np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0])


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.default()


def _straight_run(model: RobotModel, vx_mps: float, x0_m: float, n: int = 40, rate_hz: float = 100.0):  # type: ignore[no-untyped-def]
    t = np.arange(n) / rate_hz
    coords = np.zeros((n, model.nv))
    vel = np.zeros((n, model.nv))
    names = model.coordinate_names
    coords[:, names.index("base_x")] = x0_m + vx_mps * t
    vel[:, names.index("base_x")] = vx_mps
    for k, nm in enumerate(model.joint_names[:6]):
        coords[:, names.index(nm)] = ARM_HOME[k]
    return (t * 1e9).astype(np.int64), coords, vel


def _hand(n: int, xyz: tuple[float, float, float]) -> dict[str, HumanTrack]:
    return {"right_hand": HumanTrack(BodyPart("right_hand", "hand", 0.04), np.tile(np.array(xyz), (n, 1)))}


def test_bec_damps_receding_motion_dsec_does_not(model: RobotModel) -> None:
    """The paper's core claim: global damping brakes motion away from the person, DSEC does not."""
    time_ns, coords, vel = _straight_run(model, vx_mps=-0.5, x0_m=0.0)
    humans = _hand(len(time_ns), (1.0, 0.0, 0.4))  # just in front of the bumper
    res = recompute(model, time_ns, coords, vel, default_primitives(), humans, load_body_model(), LawParams())
    assert (res.pairs["v_proj_mps"] < 0).all(), "every robot point moves away from the hand"
    assert (res.pairs["d_dsec_nspm"] == 0).all()
    assert (res.pairs["energy_j"] == 0).all()
    # BEC: 1/2 * m * 0.25 ~ 27 J > E_BEC = 6.8 J -> damping on, opposing the motion
    ke = res.robot["kinetic_energy_j"].to_numpy()
    assert ke[5] == pytest.approx(0.5 * 0.25 * model.total_mass_kg, rel=0.02)
    d_bec = res.robot["d_bec_per_s"].to_numpy()
    assert (d_bec[1:] > 0).all()
    tau = damping.bec_joint_torque(d_bec, vel, np.asarray(model.kinematics(coords).mass_matrix))
    assert (np.einsum("nv,nv->n", tau, vel)[1:] < 0).all()


def test_dsec_damps_approach_near_the_person(model: RobotModel) -> None:
    time_ns, coords, vel = _straight_run(model, vx_mps=0.5, x0_m=0.0)
    # a hand at the bumper's height (the bumper spans z 0.004-0.280 m): the base can close the gap
    humans = _hand(len(time_ns), (0.8, 0.0, 0.25))
    res = recompute(model, time_ns, coords, vel, default_primitives(), humans, load_body_model(), LawParams())
    bumper = res.pairs[res.pairs["primitive"] == "base_bumper"]
    assert bumper["closable"].all()
    assert (bumper["v_proj_mps"].iloc[1:] > 0.3).all()
    assert (bumper["energy_j"] > bumper["energy_bound_j"]).all()
    assert (bumper["d_dsec_nspm"].iloc[1:] > 0).all()


def test_pair_columns_against_independent_pinocchio(model: RobotModel) -> None:
    """E_j and m_eff of each row recomputed with plain Pinocchio calls (getFrameJacobian, Minv)."""
    rng = np.random.default_rng(11)
    n = 6
    time_ns = (np.arange(n) * 1e7).astype(np.int64)
    coords = rng.uniform(-1.0, 1.0, size=(n, model.nv))
    vel = rng.normal(0, 0.4, size=(n, model.nv))
    humans = _hand(n, (1.2, 0.3, 0.9))
    res = recompute(model, time_ns, coords, vel, default_primitives(), humans, load_body_model(), LawParams())
    assert list(res.pairs.columns) == PAIR_COLUMNS
    assert len(res.pairs) == n * len(default_primitives())
    pm = model._model
    data = pm.createData()
    qs = model.to_pinocchio_q(coords)
    for _, row in res.pairs.sample(12, random_state=1).iterrows():
        i = int(np.searchsorted(time_ns, row["time_ns"]))
        q = qs[i]
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        pin.computeJointJacobians(pm, data, q)
        fid = pm.getFrameId(row["robot_link"])
        p = np.array([row["px"], row["py"], row["pz"]])
        r = np.array([row["rx"], row["ry"], row["rz"]])
        jf = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
        jp = jf[:3] - pin.skew(p - data.oMf[fid].translation) @ jf[3:]
        minv = pin.computeMinverse(pm, data, q)
        minv = np.triu(minv) + np.triu(minv, 1).T
        inv = float(r @ jp @ minv @ jp.T @ r)
        v = float(r @ jp @ vel[i])
        assert row["m_eff_kg"] == pytest.approx(1 / inv, rel=1e-6)
        assert row["v_proj_mps"] == pytest.approx(v, abs=1e-9)
        assert row["energy_j"] == pytest.approx(0.5 * max(v, 0.0) ** 2 / inv, rel=1e-6, abs=1e-12)
        # r is the unit vector from p towards h (eq. 5)
        h = np.array([row["hx"], row["hy"], row["hz"]])
        assert np.linalg.norm(r) == pytest.approx(1.0)
        if row["distance_m"] > 1e-6:
            assert r == pytest.approx((h - p) / np.linalg.norm(h - p), abs=1e-9)


def test_directional_energy_never_exceeds_kinetic_energy(model: RobotModel) -> None:
    """Cauchy-Schwarz: 1/2 m_eff v_proj^2 <= 1/2 qdot^T M qdot, random states and directions."""
    rng = np.random.default_rng(7)
    n = 400
    coords = rng.uniform(-np.pi, np.pi, size=(n, model.nv))
    vel = rng.normal(0, 1.0, size=(n, model.nv))
    kin = model.kinematics(coords)
    ke = RobotModel.kinetic_energy(kin, vel)
    for link in ("base_link", "arm_forearm_link", "arm_wrist_3_link", "ee_link"):
        rot, trans = model.link_placement(kin, link)
        points = trans + np.einsum("nij,j->ni", rot, rng.normal(0, 0.1, 3))
        jac = model.point_jacobians(kin, link, points)
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        inv = RobotModel.inverse_directional_mass(kin, jac, u)
        v = np.einsum("nk,nkv,nv->n", u, jac, vel)
        e_dir = 0.5 * v**2 / inv
        assert np.all(e_dir <= ke * (1 + 1e-9) + 1e-12), link
        # and it is tight for the velocity that realises the effective mass: qdot* = M^-1 J^T u
        qd_star = np.linalg.solve(kin.mass_matrix, np.einsum("nkv,nk->nv", jac, u)[..., None])[..., 0]
        v_star = np.einsum("nk,nkv,nv->n", u, jac, qd_star)
        assert 0.5 * v_star**2 / inv == pytest.approx(RobotModel.kinetic_energy(kin, qd_star), rel=1e-8)


def test_bec_distance_ablation_uses_tightest_pair_bound(model: RobotModel) -> None:
    time_ns, coords, vel = _straight_run(model, vx_mps=0.3, x0_m=0.0)
    humans = _hand(len(time_ns), (1.5, 0.0, 0.4))
    params = LawParams(bec_bound="distance")
    res = recompute(model, time_ns, coords, vel, default_primitives(), humans, load_body_model(), params)
    tight = res.pairs.groupby("time_ns")["energy_bound_j"].min().to_numpy()
    assert res.robot["bec_bound_j"].to_numpy() == pytest.approx(tight)


def test_degenerate_direction_uses_previous_sample(model: RobotModel) -> None:
    """A body point exactly on a sphere primitive's centre: r_hj undefined -> last good one, flagged."""
    time_ns, coords, vel = _straight_run(model, vx_mps=0.2, x0_m=0.0, n=8)
    prim = next(p for p in default_primitives() if p.name == "ee_sphere")
    kin = model.kinematics(coords)
    rot, trans = model.link_placement(kin, prim.link)
    centre = trans + np.einsum("nij,j->ni", rot, prim.translation_m)
    track = centre + np.array([0.3, 0.0, 0.0])
    track[4:] = centre[4:]  # from sample 4 on the point sits on the centre
    humans = {"right_hand": HumanTrack(BodyPart("right_hand", "hand", 0.0), track)}
    res = recompute(model, time_ns, coords, vel, [prim], humans, load_body_model(), LawParams())
    flags = res.pairs["direction_fallback"].to_numpy()
    assert list(flags) == [False] * 4 + [True] * 4
    r = res.pairs[["rx", "ry", "rz"]].to_numpy()
    assert np.all(np.isfinite(r))
    assert r[4:] == pytest.approx(np.tile(r[3], (4, 1)))
    # the stored points stay consistent with the fallback direction: h - p = d r
    p = res.pairs[["px", "py", "pz"]].to_numpy()
    h = res.pairs[["hx", "hy", "hz"]].to_numpy()
    assert h - p == pytest.approx(res.pairs["distance_m"].to_numpy()[:, None] * r, abs=1e-9)
