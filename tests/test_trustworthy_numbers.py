"""Numbers a safety engineer can sign: contact-centred metrics, the controller's own states,
human-model provenance, bounded physics, derived defaults (issue "trustworthy numbers").

Every expectation is computed independently here: the derived defaults from the URDF's masses
(read with xml.etree, not through the model) and ISO/TS 15066 values typed out; the impact force
from the linear-spring closed form F = v sqrt(k mu); the KKT law from its formula; m_eff from
metrics.json and the URDF alone.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsec_replay.analysis import Analysis, AnalyzeOptions, analyze_recording
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics import energy, impact
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
QUICKSTART = FIXTURES / "ee_hand_dsec_t000.bag"
COLLISION_FIXTURES = [
    "ee_hand_bec_t000.bag", "ee_hand_dsec_t000.bag", "elbow_body_bec_t000_ros2", "elbow_body_dsec_t000_ros2",
    "platform_foot_bec_t000.mcap", "platform_foot_dsec_t000.mcap", "unexpected_obstacle_bec_t000.bag",
    "unexpected_obstacle_dsec_t000.bag",
]  # fmt: skip


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"bundled fixture {path.name} is missing (run `make fixtures`)")
    return path


@cache
def _analysis(name: str, counterfactual: bool = True, sensitivity: bool = False) -> Analysis:
    opts = AnalyzeOptions(counterfactual=counterfactual, rerun=False, sensitivity=sensitivity)
    return analyze_recording(_need(FIXTURES / name), opts)


def _urdf_total_mass_kg(urdf_text: str) -> float:
    root = ET.fromstring(urdf_text)
    return sum(float(m.get("value", "0")) for m in root.iter("mass"))


# ------------------------------------------------------------------ derived defaults


def test_derived_defaults_recomputed_from_the_urdf_and_the_iso_table() -> None:
    model = RobotModel.default()
    mass = _urdf_total_mass_kg(model.urdf_text)
    assert mass == pytest.approx(model.total_mass_kg, rel=1e-9)
    law = LawParams().resolve(model.total_mass_kg)
    # ISO/TS 15066 Table A.2/A.3 typed out: hand F_T = 2 x 140 N, K = 75 N/mm; lower leg 2 x 130 N, 60 N/mm
    for region, f_t, k in (("hand", 280.0, 75e3), ("lower_leg", 260.0, 60e3), ("chest", 280.0, 25e3)):
        e_t = f_t**2 / (2 * k)
        e_min = (0.5 * f_t) ** 2 / (2 * k)
        e_max = 0.5 * mass * 0.5**2
        lam = -math.log(1.0 - (e_t - e_min) / e_max) / 0.01
        bound = law.bound_for(load_body_model().region(region))
        assert bound.e_min_j == pytest.approx(e_min, rel=1e-12)
        assert bound.e_max_j == pytest.approx(e_max, rel=1e-12)
        assert bound.decay_per_m == pytest.approx(lam, rel=1e-12)
        # the criterion: the bound reaches E_T exactly at the tracking error
        assert energy.energy_bound_j(0.01, bound) == pytest.approx(e_t, rel=1e-9)
        # the whole robot at the reduced speed meets the bound far beyond the tracking error
        e_nom = 0.5 * mass * 0.25**2
        d_brake = -math.log(1.0 - (e_nom - e_min) / e_max) / lam
        assert d_brake > 5 * 0.01  # hand 0.20 m, lower leg 0.18 m, chest 0.06 m
        assert law.derivation(load_body_model().region(region))["braking_distance_at_reduced_speed_m"] == pytest.approx(d_brake)
    assert law.bec_bound_j == pytest.approx(0.5 * mass * 0.25**2, rel=1e-12)  # 6.80 J on 217.5 kg
    assert law.bec_bound_j == pytest.approx(6.798, abs=1e-3)
    assert law.e_max_j == pytest.approx(27.19, abs=0.01)


def test_an_unresolved_law_refuses_to_guess_the_robot_mass() -> None:
    from dsec_replay.errors import PhysicsError

    with pytest.raises(PhysicsError, match="resolve"):
        LawParams().bound_for(load_body_model().region("hand"))
    given = LawParams(e_max_j=10.0, bec_bound_j=2.0).resolve(100.0)
    assert (given.e_max_j, given.bec_bound_j) == (10.0, 2.0)  # explicit values are kept


# ------------------------------------------------------------------ bounded, continuous physics


def test_directional_energy_goes_to_zero_with_speed_in_an_immovable_direction() -> None:
    m_total = 217.5
    inv = impact.capped_inverse_mass_per_kg(np.array([0.0, 1e-12, 1e-3, 0.5]), m_total)
    for v in (1e-2, 1e-4, 1e-6):
        e = energy.directional_energy_j(np.full(4, v), inv)
        assert np.all(np.isfinite(e))
        assert e[0] == pytest.approx(0.5 * m_total * v**2)  # never more than the whole robot
        assert e[3] == pytest.approx(0.5 * 2.0 * v**2)


def test_quickstart_outputs_are_finite_and_bounded() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    m_total = a.model.total_mass_kg
    for name, table in (("pairs", a.pairs), ("robot", a.robot)):
        num = table.select_dtypes(include=[np.number])
        bad = [c for c in num.columns if not np.all(np.isfinite(num[c].to_numpy(dtype=float)))]
        assert not bad, f"{name}.parquet columns with inf/NaN: {bad}"
    assert (a.pairs["m_eff_kg"] <= m_total + 1e-9).all()
    # E_j <= 1/2 M v_proj^2 (the capped mass) and 0 when receding
    v = a.pairs["v_proj_mps"].to_numpy()
    assert np.all(a.pairs["energy_j"].to_numpy() <= 0.5 * m_total * np.maximum(v, 0.0) ** 2 + 1e-12)
    # the DSEC damping never exceeds the stability clip 0.5 m_eff / dt
    for source, grp in a.pairs.groupby("source"):
        dt = float(np.median(np.diff(np.unique(grp["time_ns"].to_numpy())))) * 1e-9
        assert np.all(grp["d_dsec_nspm"].to_numpy() <= 0.5 * grp["m_eff_kg"].to_numpy() / dt * (1 + 1e-9)), source


def test_pairs_the_robot_cannot_close_are_never_damped() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    bumper = a.pairs[a.pairs["pair"] == "base_bumper~right_hand"]
    assert len(bumper) and not bumper["closable"].any()  # the hand is far above the bumper
    assert (bumper["d_dsec_nspm"] == 0.0).all()
    foot = _analysis("platform_foot_dsec_t000.mcap", counterfactual=False)
    touch = foot.pairs[foot.pairs["pair"] == "base_bumper~right_foot"]
    assert touch["closable"].all()  # the foot is at the bumper's height


def test_excluded_pairs_are_not_damped_by_the_recompute_or_the_engine() -> None:
    law = LawParams(exclude_pairs=("shoulder~*",))
    assert not law.monitors("shoulder", "shoulder_link", "right_hand")
    assert law.monitors("ee_sphere", "ee_link", "right_hand")
    only = LawParams(include_pairs=("ee_link~right_hand",))
    assert only.monitors("ee_sphere", "ee_link", "right_hand") and not only.monitors("wrist", "wrist_link", "right_hand")
    a = analyze_recording(_need(QUICKSTART), AnalyzeOptions(rerun=False, sensitivity=False, controllers=("dsec",), law=law))
    shoulder = a.pairs[a.pairs["primitive"] == "shoulder"]
    assert len(shoulder) and not shoulder["monitored"].any()
    replay = shoulder[shoulder["source"] == "dsec"]
    assert len(replay) and (replay["d_dsec_nspm"] == 0.0).all()  # the engine honours the exclusion
    # the recorded controller (run without the exclusion) did brake there: its own state is kept
    rec = shoulder[shoulder["source"] == "recorded"]
    assert (rec.loc[rec["d_dsec_nspm"] > 0, "controller_state"] == "recorded").all()


# ------------------------------------------------------------------ contacts and headline


def test_quickstart_headline_is_the_end_effector_contact() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    rec = a.metrics["sources"]["recorded"]
    assert rec["worst_contact"]["pair"] == "ee_sphere~right_hand"
    assert rec["worst_contact"]["force_kind"] == "measured"
    assert rec["max_energy_ratio_before_contact"] <= 1.05
    for source, s in a.metrics["sources"].items():
        w = s["worst_contact"]
        assert w is not None and w["body_part"] == "right_hand", source
        assert {"pair", "start_s", "start_ns", "impact_speed_mps", "predicted_impact_force_n", "danger_index",
                "peak_force_n", "force_kind", "limits"} <= set(w)  # fmt: skip
        assert w["limits"]["f_t_n"] == 280.0 and w["limits"]["f_qs_n"] == 140.0
        hz = s["hazard"]["peak_predicted_impact_force_n_at"]
        assert hz is None or {"pair", "time_s", "distance_m"} <= set(hz)
    # one FI impact = one contact, its bounces counted
    fi = a.metrics["sources"]["fi"]["contacts"]
    assert len([c for c in fi if c["pair"] == "ee_sphere~right_hand"]) == 1
    assert a.metrics["sources"]["fi"]["worst_contact"]["bounces"] >= 2


@pytest.mark.parametrize("name", COLLISION_FIXTURES)
def test_predicted_impact_force_matches_the_simulated_impact(name: str) -> None:
    a = _analysis(name)
    region = load_body_model().region(a.metrics["sources"]["fi"]["worst_contact"]["body_region"])
    for source in ("fi", "bec", "dsec"):
        w = a.metrics["sources"][source]["worst_contact"]
        assert w is not None, source
        # the linear-spring closed form from the contact's own columns
        mu = 1.0 / (1.0 / region.m_h_kg + 1.0 / w["m_eff_kg"])
        assert w["predicted_impact_force_n"] == pytest.approx(w["impact_speed_mps"] * math.sqrt(region.k_n_per_m * mu), rel=1e-9)
        half_period_s = math.pi * math.sqrt(mu / region.k_n_per_m)
        if half_period_s > 0.03:
            # a long contact (a 75 kg leg, a 40 kg torso: 0.1-0.2 s): the robot's drives (base
            # velocity loop, impedance) keep pushing through it, which the free two-body closed form
            # leaves out (up to +60 % measured), and several primitives of one arm touching the torso
            # at once share the force (down to -10 % measured): a band instead of 25 %
            ratio = w["impact_peak_force_n"] / w["predicted_impact_force_n"]
            assert 0.8 <= ratio <= 1.6, (source, ratio, w)
        else:
            assert w["predicted_impact_force_n"] == pytest.approx(w["impact_peak_force_n"], rel=0.25), (source, w)


def test_phases_separate_the_approach_from_the_contact() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    s = a.metrics["sources"]
    assert s["fi"]["max_energy_ratio_before_contact"] > 1.05  # fixed impedance ignores the bound
    assert s["fi"]["time_over_bound_before_contact_s"] > 0.0
    assert s["dsec"]["time_over_bound_before_contact_s"] == 0.0
    assert s["bec"]["energy_bound"]["before_contact"]["max_energy_ratio"] < 1.0
    # the phase's pair and time are named and real
    b = s["fi"]["energy_bound"]["before_contact"]
    assert b["pair"] in set(a.pairs["pair"]) and 0.0 <= b["time_s"] < s["fi"]["first_contact_s"]


# ------------------------------------------------------------------ the controller's own states


def test_counterfactual_rows_carry_the_simulated_controller_and_satisfy_its_law() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    LawParams().resolve(a.model.total_mass_kg)
    p = a.pairs[a.pairs["source"] == "dsec"]
    mon = p[p["monitored"] & p["closable"]]
    assert (mon["controller_state"] == "simulated").all()
    dt = float(np.median(np.diff(np.unique(p["time_ns"].to_numpy())))) * 1e-9
    assert dt == pytest.approx(1e-3)
    # the KKT identity with the rows' own columns where the law applied damping
    on = mon[mon["binding"]]
    assert len(on) > 10
    v2 = on["v_proj_mps"].to_numpy() ** 2
    num = on["p_ext_w"] + (on["energy_j"] - on["energy_bound_j"]) / dt - on["energy_bound_rate_jps"]
    want = np.minimum(np.maximum(num.to_numpy() / v2, 0.0), 0.5 * on["m_eff_kg"].to_numpy() / dt)
    assert on["d_dsec_nspm"].to_numpy() == pytest.approx(want, rel=1e-6)
    assert on["p_damp_w"].to_numpy() == pytest.approx(on["d_dsec_nspm"].to_numpy() * v2, rel=1e-9)
    # E_{n+1} <= Ē_{n+1} + the one-step tolerance |ΔE| + |ΔĒ| before the first contact
    first = a.metrics["input"]["start_ns"] + round(a.metrics["sources"]["dsec"]["first_contact_s"] * 1e9)
    for pair, g in mon.groupby("pair"):
        g = g.sort_values("time_ns")
        e, b = g["energy_j"].to_numpy(), g["energy_bound_j"].to_numpy()
        feas = g["dsec_feasible"].to_numpy(dtype=bool)
        pre = g["time_ns"].to_numpy() < first
        tol = np.abs(np.diff(e)) + np.abs(np.diff(b))
        use = pre[1:] & feas[:-1]
        assert np.all((e[1:] - b[1:] - tol)[use] <= 1e-9), pair
    # FI applies nothing
    fi = a.pairs[a.pairs["source"] == "fi"]
    assert (fi["d_dsec_nspm"] == 0.0).all() and (fi["p_damp_w"] == 0.0).all()


def test_recorded_controller_state_is_used_and_its_residual_reported() -> None:
    a = _analysis("ee_hand_dsec_t000.bag")
    info = a.metrics["controller_state"]
    assert info["recorded"] is True
    res = info["residual"]
    assert {"energy_j", "energy_bound_j", "d_dsec_nspm"} <= set(res)
    assert res["energy_bound_j"]["correlation"] > 0.95  # the same bound, recomputed from noisy joints
    rec = a.pairs[a.pairs["source"] == "recorded"]
    assert (rec["controller_state"] == "recorded").mean() > 0.9


def test_internal_states_figure_names_the_binding_pair_of_dsec() -> None:
    from dsec_replay.render.figures import plotted_pair as _plotted

    a = _analysis("ee_hand_dsec_t000.bag")
    source, pair = _plotted(a)
    assert source == "dsec"
    braking = a.metrics["sources"]["dsec"]["braking"]
    assert pair == braking[0]["pair"] == a.metrics["sources"]["dsec"]["binding_pair"]
    # braking time and dissipated energy recomputed from the rows
    g = a.pairs[(a.pairs["source"] == "dsec") & (a.pairs["pair"] == pair)]
    assert braking[0]["braking_time_s"] == pytest.approx(g["binding"].sum() * 1e-3)
    assert braking[0]["dissipated_energy_j"] == pytest.approx(float(g.loc[g["binding"], "p_damp_w"].sum()) * 1e-3)


# ------------------------------------------------------------------ provenance


def test_metrics_json_alone_with_the_urdf_reproduces_m_eff() -> None:
    a = _analysis("ee_hand_dsec_t000.bag", counterfactual=False)
    m = a.metrics
    model = RobotModel.from_urdf_string(a.model.urdf_text, base=m["model"]["base"])
    model.set_armature(m["model"]["armature_kgm2"])
    assert m["model"]["armature_kgm2"], "the default model has reflected rotor inertia"
    row = a.pairs[(a.pairs["source"] == "recorded") & (a.pairs["pair"] == "ee_sphere~right_hand")].iloc[300]
    rob = a.robot[(a.robot["source"] == "recorded") & (a.robot["time_ns"] == row["time_ns"])].iloc[0]
    q = np.array([[rob[n] if n in rob else rob[f"q_{n}"] for n in m["model"]["coordinates"]]])
    kin = model.kinematics(q)
    link = next(p for p in m["model"]["primitives"] if p["name"] == "ee_sphere")["link"]
    jac = model.point_jacobians(kin, link, np.array([[row["px"], row["py"], row["pz"]]]))
    inv = RobotModel.inverse_directional_mass(kin, jac, np.array([[row["rx"], row["ry"], row["rz"]]]))
    assert min(1.0 / float(inv[0]), m["model"]["total_mass_kg"]) == pytest.approx(row["m_eff_kg"], rel=1e-9)
    for key in ("e_max_j", "bec_bound_j", "contact_force_fraction", "tracking_error_m", "robot_mass_kg"):
        assert m["config"]["law"][key] is not None
    assert m["config"]["bounds"]["hand"]["e_min_j"] == pytest.approx(140.0**2 / 150e3)


def test_the_human_model_comes_from_the_recording_and_is_recorded() -> None:
    a = _analysis("ee_hand_dsec_t000.bag", counterfactual=False)
    hand = next(h for h in a.metrics["human_model"] if h["part"] == "right_hand")
    assert hand["radius_m"] == pytest.approx(0.04)  # the scenario's hand, not a generic 5 cm
    assert hand["radius_source"] == "run_info" and hand["region"] == "hand"


def test_sensitivity_to_a_one_centimetre_tracking_error() -> None:
    a = _analysis("ee_hand_dsec_t000.bag", counterfactual=False, sensitivity=True)
    sens = a.metrics["sensitivity"]
    assert sens["human_position_error_m"] == 0.01 and len(sens["shifts"]) == 6
    for key, r in sens["headline"].items():
        if "min" in r:
            assert r["min"] <= r["nominal"] <= r["max"], key
    # moving the hand 1 cm towards the approaching tool makes the approach faster, never slower
    assert sens["headline"]["predicted_impact_force_n"]["max"] >= sens["headline"]["predicted_impact_force_n"]["nominal"]
    assert isinstance(sens["depends_on_tracking"], list)


def test_contact_records_hold_their_iso_limits_and_transferred_energy() -> None:
    a = _analysis("platform_foot_bec_t000.mcap", counterfactual=False)
    w = a.metrics["sources"]["recorded"]["worst_contact"]
    assert w["body_part"] == "right_foot" and w["body_region"] == "lower_leg"
    assert w["force_kind"] == "predicted"  # the wrist sensor cannot see the bumper
    region = load_body_model().region("lower_leg")
    mu = 1.0 / (1.0 / region.m_h_kg + 1.0 / w["m_eff_kg"])
    assert w["transferred_energy_j"] == pytest.approx(0.5 * mu * w["impact_speed_mps"] ** 2)
    assert w["limits"]["f_t_n"] == 260.0 and w["within_transient_limit"] == (w["peak_force_n"] <= 260.0)
    assert isinstance(pd.Timestamp(w["start_ns"]), pd.Timestamp)
