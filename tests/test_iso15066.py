"""Tests of the ISO/TS 15066 body model (data, lookup, derived limits and the contact check).

Expected numbers are typed in from independent sources, never read back from the TOML:
the research notes' tables (/work/shared/research/safety_control.md section 2.2 / 2.3, themselves
transcribed from public code citing ISO/TS 15066 Annex A), the DSEC-Aware paper's Table I, and
hand calculations written out in the test.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from dsec_replay.errors import InputError, PhysicsError
from dsec_replay.physics.body_model import (
    ENERGY_SOURCE_F_T,
    ENERGY_SOURCE_TABLE_A4,
    BodyModel,
    BodyRegion,
    load_body_model,
)
from dsec_replay.physics.iso15066 import (
    ENERGY_SOURCE_F_QS,
    check_contact,
    max_relative_speed_mps,
    reduced_mass_kg,
    transferred_energy_j,
)

ISO_IDS = (
    "skull_forehead",
    "face",
    "neck",
    "back_shoulders",
    "chest",
    "abdomen",
    "pelvis",
    "upper_arm",
    "lower_arm",
    "hand",
    "thigh_knee",
    "lower_leg",
)

# Notes section 2.3: id -> (name, F_QS N, F_T N or None, p_QS min, p_QS max N/cm^2, K N/mm, m_H kg,
#                          E Table A.4 J, verified flag)
NOTES_A3_A4: dict[str, tuple[str, float, float | None, float, float, float, float, float, bool]] = {
    "skull_forehead": ("Skull and forehead", 130, None, 110, 130, 150, 4.4, 0.23, False),
    "face": ("Face", 65, None, 110, 110, 75, 4.4, 0.11, True),
    "neck": ("Neck", 150, 300, 140, 210, 50, 1.2, 0.84, False),
    "back_shoulders": ("Back and shoulders", 210, 420, 160, 210, 35, 40, 2.5, True),
    "chest": ("Chest", 140, 280, 120, 170, 25, 40, 1.6, True),
    "abdomen": ("Abdomen", 110, 220, 140, 140, 10, 40, 2.4, False),
    "pelvis": ("Pelvis", 180, 360, 210, 210, 25, 40, 2.6, False),
    "upper_arm": ("Upper arms and elbow joints", 150, 300, 190, 220, 30, 3, 1.5, True),
    "lower_arm": ("Lower arms and wrist joints", 160, 320, 180, 190, 40, 2, 1.3, True),
    "hand": ("Hands and fingers", 140, 280, 190, 300, 75, 0.6, 0.49, True),
    "thigh_knee": ("Thighs and knees", 220, 440, 220, 250, 50, 75, 1.9, True),
    "lower_leg": ("Lower legs", 130, 260, 210, 220, 60, 75, 0.52, False),
}

# Notes section 2.3 columns "E_calc = F_T^2/2k (J)" and "v_rel,max (m/s), m_R = 10 kg"; for
# skull and face the bracketed values use F = 2 F_QS "if applied".
NOTES_E_CALC_J = {
    "skull_forehead": 0.225,
    "face": 0.113,
    "neck": 0.900,
    "back_shoulders": 2.520,
    "chest": 1.568,
    "abdomen": 2.420,
    "pelvis": 2.592,
    "upper_arm": 1.500,
    "lower_arm": 1.280,
    "hand": 0.523,
    "thigh_knee": 1.936,
    "lower_leg": 0.563,
}
NOTES_V_MAX_10KG = {
    "skull_forehead": 0.384,
    "face": 0.272,
    "neck": 1.296,
    "back_shoulders": 0.794,
    "chest": 0.626,
    "abdomen": 0.778,
    "pelvis": 0.805,
    "upper_arm": 1.140,
    "lower_arm": 1.239,
    "hand": 1.359,
    "thigh_knee": 0.662,
    "lower_leg": 0.357,
}
NOTES_V_MAX_30KG = {
    "back_shoulders": 0.542,
    "chest": 0.428,
    "abdomen": 0.531,
    "pelvis": 0.550,
    "upper_arm": 1.049,
    "lower_arm": 1.168,
    "hand": 1.333,
    "thigh_knee": 0.425,
    "lower_leg": 0.229,
}

# Notes section 2.2 (Table A.2), spot checks: (region, area name, side, p_QS N/cm^2, F_QS N, row #)
NOTES_A2_AREAS = [
    ("skull_forehead", "Middle of forehead", None, 130, 130, 1),
    ("skull_forehead", "Temple", None, 110, 130, 2),
    ("face", "Masticatory muscle", None, 110, 65, 3),
    ("neck", "Seventh neck muscle", None, 210, 150, 5),
    ("back_shoulders", "Fifth lumbar vertebra", None, 210, 210, 7),
    ("chest", "Sternum", None, 120, 140, 8),
    ("abdomen", "Abdominal muscle", None, 140, 110, 10),
    ("pelvis", "Pelvic bone", None, 210, 180, 11),
    ("upper_arm", "Humerus", None, 220, 150, 13),
    ("lower_arm", "Arm nerve", None, 180, 160, 16),
    ("hand", "Forefinger pad", "dominant", 300, 140, 17),
    ("hand", "Forefinger pad", "non_dominant", 270, 140, 18),
    ("hand", "Forefinger end joint", "non_dominant", 220, 140, 20),
    ("hand", "Back of the hand", "non_dominant", 190, 140, 25),
    ("thigh_knee", "Kneecap", None, 220, 220, 27),
    ("lower_leg", "Calf muscle", None, 210, 130, 29),
]
# Number of Table A.2 rows per region (29 in all).
NOTES_A2_COUNT = {
    "skull_forehead": 2, "face": 1, "neck": 2, "back_shoulders": 2, "chest": 2, "abdomen": 1,
    "pelvis": 1, "upper_arm": 2, "lower_arm": 3, "hand": 9, "thigh_knee": 2, "lower_leg": 2,
}


@pytest.fixture(scope="module")
def iso() -> BodyModel:
    return load_body_model("iso15066")


@pytest.fixture(scope="module")
def paper() -> BodyModel:
    return load_body_model("dsec-table1")


def _raw_toml(name: str) -> dict[str, object]:
    text = resources.files("dsec_replay.physics").joinpath("data", name).read_text(encoding="utf-8")
    return tomllib.loads(text)


# --------------------------------------------------------------------------- data


def test_iso_profile_has_all_twelve_regions_with_attribution(iso: BodyModel) -> None:
    assert iso.ids == ISO_IDS
    assert iso.profile == "iso15066"
    for needle in ("ISO/TS 15066:2016", "A.2", "A.4"):
        assert needle in iso.attribution
    raw = _raw_toml("iso15066.toml")
    assert "copyright" in raw["profile"]  # type: ignore[operator]
    for rid, reg in raw["regions"].items():  # type: ignore[union-attr]
        for key in ("name", "f_qs_n", "p_qs_n_per_cm2_min", "p_qs_n_per_cm2_max", "k_n_per_mm",
                    "m_h_kg", "e_iso_j", "e_iso_verified", "areas"):
            assert key in reg, (rid, key)
        assert ("f_t_n" in reg) == reg.get("transient_applicable", True), rid


@pytest.mark.parametrize("rid", ISO_IDS)
def test_iso_region_values_match_notes(iso: BodyModel, rid: str) -> None:
    name, f_qs, f_t, p_min, p_max, k, m_h, e_iso, verified = NOTES_A3_A4[rid]
    r = iso.region(rid)
    assert r.id == rid and r.name == name and r.source == "iso15066"
    assert r.f_qs_n == f_qs
    assert r.f_t_n == f_t
    assert r.transient_applicable is (f_t is not None)
    if f_t is not None:
        assert r.f_t_n == 2 * r.f_qs_n  # Table A.2 footnote c
    assert r.p_qs_range_n_per_cm2 == (p_min, p_max)
    assert r.k_n_per_m == pytest.approx(1000.0 * k)  # N/mm -> N/m
    assert r.k_n_per_mm == pytest.approx(k)
    assert r.m_h_kg == m_h
    assert r.e_iso_j == e_iso
    assert r.e_iso_verified is verified
    assert r.e_iso_source
    assert len(r.areas) == NOTES_A2_COUNT[rid]
    # The region's pressure range spans its Table A.2 areas.
    ps = [a.p_qs_n_per_cm2 for a in r.areas]
    assert (min(ps), max(ps)) == (p_min, p_max)
    assert all(a.f_qs_n == f_qs for a in r.areas)


def test_table_a2_has_29_areas_numbered_1_to_29(iso: BodyModel) -> None:
    numbers = sorted(a.number for r in iso.regions.values() for a in r.areas if a.number)
    assert numbers == list(range(1, 30))


@pytest.mark.parametrize(("rid", "area", "side", "p_qs", "f_qs", "number"), NOTES_A2_AREAS)
def test_table_a2_area_spot_checks(
    iso: BodyModel, rid: str, area: str, side: str | None, p_qs: float, f_qs: float, number: int
) -> None:
    matches = [a for a in iso.region(rid).areas if a.name == area and a.side == side]
    assert len(matches) == 1
    a = matches[0]
    assert (a.p_qs_n_per_cm2, a.f_qs_n, a.number) == (p_qs, f_qs, number)


def test_pressure_limits_per_area_and_transient(iso: BodyModel) -> None:
    hand = iso.region("hand")
    assert hand.pressure_limit_n_per_cm2(transient=False) == 190.0  # lowest area (back of ND hand)
    assert hand.pressure_limit_n_per_cm2(transient=True) == 380.0  # 2x
    assert hand.pressure_limit_n_per_cm2(transient=False, area="palm") == 260.0
    # "Forefinger pad" matches D (300) and ND (270): the lower one is used.
    assert hand.pressure_limit_n_per_cm2(transient=False, area="Forefinger pad") == 270.0
    assert hand.pressure_limit_n_per_cm2(transient=True, area="forefinger_pad_dominant") == 600.0
    face = iso.region("face")
    assert face.pressure_limit_n_per_cm2(transient=True) == 110.0  # no transient value: stays p_QS
    with pytest.raises(InputError, match="valid areas"):
        hand.pressure_limit_n_per_cm2(area="elbow")


def test_energy_limit_default_and_choice_recorded(iso: BodyModel) -> None:
    hand = iso.region("hand")  # verified Table A.4
    assert hand.energy_limit_j() == 0.49
    assert hand.energy_limit_source() == ENERGY_SOURCE_TABLE_A4
    assert hand.energy_limit_j(use_table_a4=False) == pytest.approx(280.0**2 / (2 * 75_000.0))
    assert hand.energy_limit_source(use_table_a4=False) == ENERGY_SOURCE_F_T
    neck = iso.region("neck")  # unverified Table A.4 (0.84 J): default is F_T^2/(2k)
    assert neck.energy_limit_j() == pytest.approx(0.900)
    assert neck.energy_limit_source() == ENERGY_SOURCE_F_T
    assert neck.energy_limit_j(include_unverified=True) == 0.84
    # Skull: no transient value, F_QS is used (conservative): 130^2 / (2 * 150000).
    assert iso.region("skull_forehead").energy_limit_j() == pytest.approx(0.056333, abs=1e-6)


@pytest.mark.parametrize("rid", ISO_IDS)
def test_e_calc_matches_notes(iso: BodyModel, rid: str) -> None:
    r = iso.region(rid)
    f_n = r.f_t_n if r.f_t_n is not None else 2.0 * r.f_qs_n  # notes' bracketed "if applied"
    assert f_n**2 / (2.0 * r.k_n_per_m) == pytest.approx(NOTES_E_CALC_J[rid], abs=1e-3)
    if r.transient_applicable:
        assert r.energy_limit_j(use_table_a4=False) == pytest.approx(NOTES_E_CALC_J[rid], abs=1e-3)


def test_table_a4_verified_values_agree_with_f_t_squared_over_2k(iso: BodyModel) -> None:
    # Independent consistency check of the transcription: where Table A.4 was verified and the
    # notes found it consistent, E_ISO equals F_T^2/(2K) to the table's 2 significant digits.
    for rid in ("back_shoulders", "chest", "upper_arm", "lower_arm", "thigh_knee"):
        r = iso.region(rid)
        assert r.e_iso_j == pytest.approx(r.energy_limit_j(use_table_a4=False), rel=0.03), rid


# --------------------------------------------------------------------------- speeds, masses


@pytest.mark.parametrize("rid", ISO_IDS)
def test_max_relative_speed_10kg_matches_notes(iso: BodyModel, rid: str) -> None:
    r = iso.region(rid)
    force = None if r.transient_applicable else 2.0 * r.f_qs_n
    v = max_relative_speed_mps(r, 10.0, force_limit_n=force)
    assert float(v) == pytest.approx(NOTES_V_MAX_10KG[rid], abs=1e-3)


@pytest.mark.parametrize("rid", sorted(NOTES_V_MAX_30KG))
def test_max_relative_speed_30kg_matches_notes(iso: BodyModel, rid: str) -> None:
    assert float(max_relative_speed_mps(iso.region(rid), 30.0)) == pytest.approx(
        NOTES_V_MAX_30KG[rid], abs=1e-3
    )


def test_max_relative_speed_vectorized_and_transient_fallback(iso: BodyModel) -> None:
    chest = iso.region("chest")
    v = max_relative_speed_mps(chest, np.array([10.0, 30.0, np.inf]))
    assert v.shape == (3,)
    # m_r = inf -> mu = m_h = 40 kg: 280 / sqrt(40 * 25000) = 0.28 m/s.
    np.testing.assert_allclose(v, [0.626, 0.428, 0.28], atol=1e-3)
    # Speeds fall as the robot mass grows.
    assert np.all(np.diff(v) < 0)
    face = iso.region("face")  # F_QS used: 65 / sqrt(3.0556 * 75000) = 0.1358 m/s
    assert float(max_relative_speed_mps(face, 10.0)) == pytest.approx(0.1358, abs=1e-4)
    # Force limits broadcast too: speed is linear in the force.
    vv = max_relative_speed_mps(chest, 10.0, force_limit_n=np.array([140.0, 280.0]))
    np.testing.assert_allclose(vv, [0.313, 0.626], atol=1e-3)


def test_reduced_mass_closed_form_and_guards() -> None:
    assert float(reduced_mass_kg(0.6, 10.0)) == pytest.approx(6.0 / 10.6)  # 0.566 kg
    assert float(reduced_mass_kg(4.0, 4.0)) == pytest.approx(2.0)
    out = reduced_mass_kg(np.array([0.6, 2.0]), np.array([[10.0], [np.inf]]))
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, [[6.0 / 10.6, 20.0 / 12.0], [0.6, 2.0]])
    # m_r = inf guarded explicitly (no NaN); a huge finite mass does not overflow either.
    assert float(reduced_mass_kg(40.0, np.inf)) == 40.0
    assert float(reduced_mass_kg(40.0, 1e308)) == pytest.approx(40.0)
    assert not np.any(np.isnan(reduced_mass_kg(75.0, np.array([1e-300, 1.0, np.inf]))))
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(PhysicsError):
            reduced_mass_kg(1.0, bad)
    for bad in (0.0, np.inf, np.nan):
        with pytest.raises(PhysicsError):
            reduced_mass_kg(bad, 10.0)
    with pytest.raises(PhysicsError, match="broadcast"):
        reduced_mass_kg(np.ones(2), np.ones(3))


def test_transferred_energy_half_mu_v_squared(iso: BodyModel) -> None:
    hand = iso.region("hand")
    e = transferred_energy_j(hand, 10.0, np.array([0.0, 1.0, -2.0]))
    np.testing.assert_allclose(e, 0.5 * (6.0 / 10.6) * np.array([0.0, 1.0, 4.0]))
    # Energy balance: at v_rel,max the transferred energy equals F_T^2/(2k).
    v_max = max_relative_speed_mps(hand, 10.0)
    assert float(transferred_energy_j(hand, 10.0, v_max)) == pytest.approx(280.0**2 / 150_000.0)
    assert float(transferred_energy_j(hand, np.inf, 1.0)) == pytest.approx(0.3)  # 1/2 * 0.6 * 1
    with pytest.raises(PhysicsError):
        transferred_energy_j(hand, 10.0, np.inf)
    with pytest.raises(PhysicsError):
        transferred_energy_j(hand, 10.0, np.nan)


# --------------------------------------------------------------------------- paper profile


def test_paper_table_i_profile(paper: BodyModel, iso: BodyModel) -> None:
    assert paper.profile == "dsec-table1"
    assert "Table I" in paper.attribution
    assert paper.ids == ("skull_forehead", "face", "lower_arm", "hand")
    # Table I: Forehead k 150 N/mm, m_h 4.4, F 130, P 110; Face 75, 4.4, 65, 110;
    # Forearm 40, 2, 160~320, 180~360; Hand 75, 0.6, 140~280, 190~380.
    expected = {
        "forehead": (150.0, 4.4, 130.0, None, 110.0),
        "face": (75.0, 4.4, 65.0, None, 110.0),
        "forearm": (40.0, 2.0, 160.0, 320.0, 180.0),
        "hand": (75.0, 0.6, 140.0, 280.0, 190.0),
    }
    for part, (k, m_h, f_qs, f_t, p_qs) in expected.items():
        r = paper.region(part)
        assert r.source == "dsec-table1"
        assert r.k_n_per_m == pytest.approx(1000.0 * k)
        assert r.m_h_kg == m_h
        assert r.f_qs_n == f_qs and r.f_t_n == f_t
        assert r.transient_applicable is (f_t is not None)
        assert r.p_qs_range_n_per_cm2 == (p_qs, p_qs)
        assert r.e_iso_j is None
        assert r.energy_limit_source() == ENERGY_SOURCE_F_T
    # The printed pressure maximum is the transient limit (2x): 360 and 380 N/cm^2.
    assert paper.region("forearm").pressure_limit_n_per_cm2(transient=True) == 360.0
    assert paper.region("hand").pressure_limit_n_per_cm2(transient=True) == 380.0
    # Table I agrees with ISO/TS 15066 for K, m_H and F of the four regions.
    for rid in paper.ids:
        a, b = paper.region(rid), iso.region(rid)
        assert (a.k_n_per_m, a.m_h_kg) == (b.k_n_per_m, b.m_h_kg)
        assert (a.f_qs_n, a.f_t_n) == (b.f_qs_n, b.f_t_n)


def test_paper_table_i_printed_columns_kept_verbatim() -> None:
    raw = _raw_toml("dsec_table1.toml")["regions"]
    printed = {  # Table I: region -> (shore, F min, F max, P min, P max)
        "skull_forehead": ("Forehead", 70, 130, 130, 110, 110),
        "face": ("Face", 70, 65, 65, 110, 110),
        "lower_arm": ("Forearm", 70, 160, 320, 180, 360),
        "hand": ("Hand", 70, 140, 280, 190, 380),
    }
    for rid, (label, shore, f_lo, f_hi, p_lo, p_hi) in printed.items():
        prov = raw[rid]["provenance"]  # type: ignore[index]
        assert prov["table_i_region"] == label
        assert prov["shore_hardness"] == shore
        assert (prov["impact_force_n_min"], prov["impact_force_n_max"]) == (f_lo, f_hi)
        assert (prov["pressure_n_per_cm2_min"], prov["pressure_n_per_cm2_max"]) == (p_lo, p_hi)


# --------------------------------------------------------------------------- lookup


@pytest.mark.parametrize(
    ("name", "rid"),
    [
        ("hand", "hand"), ("Right_Hand", "hand"), ("left_hand", "hand"), ("PALM", "hand"),
        ("finger", "hand"), ("forearm", "lower_arm"), ("wrist", "lower_arm"),
        ("left_forearm", "lower_arm"), ("right-forearm", "lower_arm"), ("left_wrist", "lower_arm"),
        ("elbow", "upper_arm"), ("right_elbow", "upper_arm"), ("upper_arm", "upper_arm"),
        ("head", "skull_forehead"), ("Forehead", "skull_forehead"), ("skull", "skull_forehead"),
        ("face", "face"), ("torso", "chest"), ("body", "chest"), ("chest", "chest"),
        ("belly", "abdomen"), ("hip", "pelvis"), ("left_hip", "pelvis"), ("thigh", "thigh_knee"),
        ("knee", "thigh_knee"), ("right_knee", "thigh_knee"), ("shin", "lower_leg"),
        ("calf", "lower_leg"), ("leg", "lower_leg"), ("foot", "lower_leg"),
        ("left_foot", "lower_leg"), ("ankle", "lower_leg"), ("Hands and fingers", "hand"),
        ("lower arm", "lower_arm"), ("  NECK ", "neck"),
    ],
)
def test_aliases_and_side_prefixes(iso: BodyModel, name: str, rid: str) -> None:
    assert iso.region(name).id == rid


def test_paper_profile_aliases(paper: BodyModel) -> None:
    assert paper.region("forehead").id == "skull_forehead"
    assert paper.region("left_forearm").id == "lower_arm"
    assert paper.region("right_hand").name == "Hand"


def test_unknown_region_error_lists_ids(iso: BodyModel, paper: BodyModel) -> None:
    with pytest.raises(InputError) as info:
        iso.region("tail")
    msg = str(info.value)
    assert "\n" not in msg and "'tail'" in msg
    for rid in ISO_IDS:
        assert rid in msg
    with pytest.raises(InputError, match="valid ids: skull_forehead, face, lower_arm, hand"):
        paper.region("chest")
    with pytest.raises(InputError):
        iso.region("left_")


def test_unknown_profile_and_bad_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unknown body-model profile"):
        load_body_model("iso99999")
    bad = tmp_path / "bad.toml"
    bad.write_text("schema_version = 1\n[profile\n", encoding="utf-8")
    with pytest.raises(InputError, match="not valid TOML"):
        load_body_model(str(bad))
    neg = tmp_path / "neg.toml"
    neg.write_text(
        'schema_version = 1\n[profile]\nname = "x"\nattribution = "y"\n'
        '[regions.hand]\nname = "Hand"\nf_qs_n = 140.0\nf_t_n = 280.0\np_qs_n_per_cm2_min = 190.0\n'
        "p_qs_n_per_cm2_max = 190.0\nk_n_per_mm = -75.0\nm_h_kg = 0.6\n",
        encoding="utf-8",
    )
    with pytest.raises(InputError, match="k_n_per_m"):
        load_body_model(neg)
    typo = tmp_path / "typo.toml"
    typo_text = neg.read_text().replace("k_n_per_mm = -75.0", "k_n_per_nm = 75.0")
    typo.write_text(typo_text, encoding="utf-8")
    with pytest.raises(InputError, match="k_n_per_mm"):
        load_body_model(typo)
    alias = tmp_path / "alias.toml"
    alias.write_text(
        neg.read_text().replace("-75.0", "75.0") + '[aliases]\nfoot = "lower_leg"\n',
        encoding="utf-8",
    )
    with pytest.raises(InputError, match="foot"):
        load_body_model(alias)


def test_custom_profile_from_path(tmp_path: Path) -> None:
    custom = tmp_path / "custom.toml"
    custom.write_text(
        'schema_version = 1\n[profile]\nname = "lab"\nattribution = "our lab"\n'
        '[regions.hand]\nname = "Hand"\nf_qs_n = 100.0\nf_t_n = 200.0\np_qs_n_per_cm2_min = 150.0\n'
        "p_qs_n_per_cm2_max = 150.0\nk_n_per_mm = 50.0\nm_h_kg = 1.0\n"
        "e_iso_j = 0.3\ne_iso_verified = true\n"
        '[aliases]\npaw = "hand"\n',
        encoding="utf-8",
    )
    model = load_body_model(str(custom))
    r = model.region("left_paw")
    assert (r.source, r.k_n_per_m, r.energy_limit_j()) == ("lab", 50_000.0, 0.3)
    # v = 200 / sqrt(mu k), mu = (1 + 1/9)^-1 = 0.9 kg -> 200 / sqrt(45000) = 0.9428 m/s
    assert float(max_relative_speed_mps(r, 9.0)) == pytest.approx(200.0 / math.sqrt(45_000.0))


def test_builtin_profile_name_spellings() -> None:
    assert load_body_model("dsec_table1").profile == "dsec-table1"
    assert load_body_model("ISO15066").profile == "iso15066"
    assert load_body_model() is load_body_model("iso15066")  # cached, immutable
    with pytest.raises(TypeError):
        load_body_model().regions["x"] = load_body_model().region("hand")  # type: ignore[index]


# --------------------------------------------------------------------------- contact check


def test_check_contact_hand_hand_calculation(iso: BodyModel) -> None:
    hand = iso.region("right_hand")
    mu = 1.0 / (1.0 / 0.6 + 1.0 / 10.0)  # 0.566 kg
    assert mu == pytest.approx(0.566, abs=1e-3)
    f1 = 1.0 * math.sqrt(75_000.0 * mu)  # linear-spring peak force at 1 m/s
    assert f1 == pytest.approx(206.0, abs=0.1)
    c = check_contact(hand, peak_force_n=f1, v_rel_mps=1.0, m_r_kg=10.0)
    assert c.verdict == "pass" and c.ok and c.reasons == ()
    assert c.force_limit_n == 280.0 and c.force_ok
    assert c.energy_j == pytest.approx(0.5 * mu) and c.energy_limit_j == 0.49
    assert c.energy_limit_source == ENERGY_SOURCE_TABLE_A4
    assert c.speed_limit_mps == pytest.approx(1.359, abs=1e-3) and c.speed_ok
    assert c.mu_kg == pytest.approx(mu)
    assert c.pressure_n_per_cm2 is None and c.pressure_ok is None

    c2 = check_contact(hand, peak_force_n=2.0 * f1, v_rel_mps=2.0, m_r_kg=10.0)
    assert c2.verdict == "fail"
    assert not c2.force_ok and not c2.speed_ok
    assert not c2.energy_ok  # 1/2 * 0.566 * 4 = 1.13 J > 0.49 J
    assert c2.energy_j == pytest.approx(2.0 * mu)
    assert len(c2.reasons) == 3 and any("412.1 N > limit 280.0 N" in r for r in c2.reasons)


def test_check_contact_pressure(iso: BodyModel) -> None:
    hand = iso.region("hand")
    # 206 N over 1 cm^2 = 206 N/cm^2 <= 2 * 190 = 380 N/cm^2; over 0.5 cm^2 = 412 > 380.
    ok = check_contact(hand, peak_force_n=206.0, v_rel_mps=1.0, m_r_kg=10.0, contact_area_cm2=1.0)
    assert ok.pressure_n_per_cm2 == pytest.approx(206.0) and ok.pressure_ok and ok.verdict == "pass"
    bad = check_contact(hand, peak_force_n=206.0, v_rel_mps=1.0, m_r_kg=10.0, contact_area_cm2=0.5)
    assert bad.pressure_limit_n_per_cm2 == 380.0 and bad.pressure_ok is False
    assert bad.verdict == "fail" and len(bad.reasons) == 1 and "pressure" in bad.reasons[0]
    with pytest.raises(PhysicsError):
        check_contact(hand, peak_force_n=206.0, v_rel_mps=1.0, m_r_kg=10.0, contact_area_cm2=0.0)


def test_check_contact_face_transient_not_permissible(iso: BodyModel) -> None:
    face = iso.region("face")
    c = check_contact(face, peak_force_n=10.0, v_rel_mps=0.05, m_r_kg=10.0)
    assert c.verdict == "not_permissible"
    assert c.force_ok and c.energy_ok and c.speed_ok  # numbers are fine, contact is not allowed
    assert "A.3.2" in c.reasons[0]
    assert c.force_limit_n == 65.0  # F_QS, conservative
    skull = check_contact(iso.region("forehead"), peak_force_n=10.0, v_rel_mps=0.05, m_r_kg=10.0)
    assert skull.verdict == "not_permissible"
    # A quasi-static (clamping) face contact below F_QS is judged on the numbers.
    q = check_contact(face, peak_force_n=50.0, v_rel_mps=0.05, m_r_kg=10.0, transient=False)
    assert q.verdict == "pass" and q.energy_limit_source == ENERGY_SOURCE_F_QS
    assert q.energy_limit_j == pytest.approx(65.0**2 / (2 * 75_000.0))


def test_check_contact_quasi_static_limits(iso: BodyModel) -> None:
    chest = iso.region("torso")
    c = check_contact(chest, peak_force_n=150.0, v_rel_mps=0.1, m_r_kg=20.0, transient=False,
                      contact_area_cm2=1.0)
    assert c.force_limit_n == 140.0 and not c.force_ok and c.verdict == "fail"
    assert c.pressure_limit_n_per_cm2 == 120.0 and not c.pressure_ok  # sternum, 150 > 120
    t = check_contact(chest, peak_force_n=150.0, v_rel_mps=0.1, m_r_kg=20.0, contact_area_cm2=1.0)
    assert t.force_limit_n == 280.0 and t.pressure_limit_n_per_cm2 == 240.0 and t.verdict == "pass"


def test_check_contact_immovable_robot_and_bad_inputs(iso: BodyModel) -> None:
    lower_leg = iso.region("left_foot")
    # m_r = inf: mu = m_h = 75 kg; speed limit 260 / sqrt(75 * 60000) = 0.1226 m/s.
    c = check_contact(lower_leg, peak_force_n=100.0, v_rel_mps=0.1, m_r_kg=math.inf)
    assert c.mu_kg == 75.0
    assert c.speed_limit_mps == pytest.approx(260.0 / math.sqrt(75.0 * 60_000.0))
    assert c.energy_j == pytest.approx(0.5 * 75.0 * 0.01)
    assert c.energy_limit_source == ENERGY_SOURCE_F_T  # Table A.4 lower legs is unverified
    assert c.verdict == "pass"
    for kwargs in (
        {"peak_force_n": -1.0, "v_rel_mps": 0.1, "m_r_kg": 10.0},
        {"peak_force_n": 1.0, "v_rel_mps": math.nan, "m_r_kg": 10.0},
        {"peak_force_n": 1.0, "v_rel_mps": 0.1, "m_r_kg": 0.0},
        {"peak_force_n": 1.0, "v_rel_mps": 0.1, "m_r_kg": np.array([1.0, 2.0])},
    ):
        with pytest.raises(PhysicsError):
            check_contact(lower_leg, **kwargs)  # type: ignore[arg-type]


def test_body_region_direct_construction_is_validated() -> None:
    kwargs: dict[str, object] = {
        "id": "x", "name": "X", "f_qs_n": 100.0, "f_t_n": 200.0,
        "p_qs_range_n_per_cm2": (100.0, 120.0),
        "k_n_per_m": 1e4, "m_h_kg": 1.0, "e_iso_j": None, "e_iso_verified": False,
        "transient_applicable": True, "source": "test",
    }
    BodyRegion(**kwargs)  # type: ignore[arg-type]
    for key, bad in (("m_h_kg", 0.0), ("k_n_per_m", -1.0), ("f_t_n", None),
                     ("p_qs_range_n_per_cm2", (120.0, 100.0))):
        with pytest.raises(PhysicsError):
            BodyRegion(**{**kwargs, key: bad})  # type: ignore[arg-type]
