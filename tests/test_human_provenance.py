"""The human body model travels with the recording, and the controller state carries power.

A simulated ee_hand run under DSEC-Aware is written with the recorder (ROS 1 bag and plain MCAP),
with the run info of ``dsec-replay simulate`` (campaign.run_info). Checked here:

* the run info carries ``humans`` (region, radius, capsule) and ``objects``;
* the run table takes each part's radius and region from the run info over the profile's, with
  exactly one warning per part where they disagree, none where they agree, and falls back to
  the profile (with a warning, never an exception) on malformed run-info entries;
* the packaged profile agrees with the simulator's scenario body parts;
* ``RunTable.controller_state(field)`` gives per-pair arrays equal to the simulator's columns at
  the 100 Hz controller-state instants, for the old fields and the new power-balance ones
  (``p_ext_w``, ``p_damp_w``, ``binding``, ``energy_bound_rate_jps``); frames without those
  columns still record (zeros, listed in ``recorder.zero_filled``, read back as NaN).
"""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from dsec_replay.errors import UsageError
from dsec_replay.io.human_parts import _apply_run_info_humans
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable import RunTable
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder import write_run
from dsec_replay.sim.run_plan import DEFAULT_START_NS, body_info, plan_run

START_NS = DEFAULT_START_NS
SEED = 3
NAMES = {"bag": "run.bag", "mcap": "run.mcap"}
#: New ControllerState arrays -> the simulator's frame column prefix.
NEW_FIELDS = {"p_ext_w": "pext", "p_damp_w": "pdamp", "binding": "bind", "energy_bound_rate_jps": "ebrate"}
#: The ee_hand scenario's body parts (dsec_replay/sim/data/scenarios.toml), written out here.
EE_HAND_HUMANS = {
    "right_hand": {"region": "hand", "radius_m": 0.04, "capsule": False},
    "chest": {"region": "chest", "radius_m": 0.15, "capsule": False},
}


def _with_power_columns(frame: pd.DataFrame, pairs: list[str]) -> pd.DataFrame:
    """The frame with pext~/pdamp~/bind~/ebrate~ columns (synthesized where the engine has none)."""
    frame = frame.copy()
    dt = 1e-3
    new: dict[str, Any] = {}
    for p in pairs:
        d, v = frame[f"d~{p}"].to_numpy(), frame[f"vproj~{p}"].to_numpy()
        pdamp = d * v * v
        cols = {
            "pdamp": pdamp,
            "bind": (d > 0).astype(np.float64),
            "pext": np.gradient(frame[f"E~{p}"].to_numpy(), dt) + pdamp,
            "ebrate": np.gradient(frame[f"Ebar~{p}"].to_numpy(), dt),
        }
        for pre, val in cols.items():
            if f"{pre}~{p}" not in frame.columns:
                new[f"{pre}~{p}"] = val
    return pd.concat([frame, pd.DataFrame(new, index=frame.index)], axis=1) if new else frame


@pytest.fixture(scope="module")
def sim() -> dict[str, Any]:
    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.physics.params import LawParams
    from dsec_replay.sim.campaign import run_info
    from dsec_replay.sim.runner import run_trial

    model = RobotModel.default()
    for attempt in range(2):
        try:
            run = run_trial("ee_hand", "dsec", model, default_primitives(), load_body_model(), trial=0, seed=0)
            break
        except Exception:  # the engine is being edited concurrently: retry once
            if attempt:
                raise
            time.sleep(30)
    pairs = list(run.result.pairs)
    frame = _with_power_columns(run.result.frame, pairs)
    result = SimResult(frame=frame, contacts=run.result.contacts, pairs=pairs, completed_s=None)
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    info = run_info(run, LawParams(), model)
    return {"run": run, "result": result, "bodies": bodies, "urdf": model.urdf_text, "info": info, "model": model}


def _short(sim: dict[str, Any], rows: int = 300, drop: tuple[str, ...] = ()) -> SimResult:
    r: SimResult = sim["result"]
    frame = r.frame.iloc[:rows]
    if drop:
        frame = frame.drop(columns=[c for c in frame.columns if c.split("~")[0] in drop])
    return SimResult(frame, r.contacts, list(r.pairs), None)


@pytest.fixture(scope="module")
def written(sim: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("prov")
    return {
        fmt: write_run(sim["result"], out / name, fmt, run_info=sim["info"], urdf_text=sim["urdf"], bodies=sim["bodies"], seed=SEED)
        for fmt, name in NAMES.items()
    }


def _table(path: Path, profile: Any = "ridgeback-6dof") -> RunTable:
    prof = load_profile(profile) if isinstance(profile, (str, Path)) else profile
    with open_recording(path) as rec:
        return build_run_table(rec, prof)


@pytest.fixture(scope="module")
def tables(written: dict[str, Path]) -> dict[str, RunTable]:
    return {fmt: _table(p) for fmt, p in written.items()}


def _part_warnings(rt: RunTable, part: str) -> list[str]:
    return [w for w in rt.header["warnings"] if w.startswith(f"human part {part}:")]


def _provenance_warnings(rt: RunTable) -> list[str]:
    return [w for w in rt.header["warnings"] if "run info" in w]


# ----------------------------------------------------------------------------- run info


@pytest.mark.parametrize("fmt", list(NAMES))
def test_run_info_carries_the_body_model(fmt: str, sim: dict[str, Any], written: dict[str, Path], tables: dict[str, RunTable]) -> None:
    assert sim["info"]["humans"] == EE_HAND_HUMANS
    assert sim["info"]["objects"] == {}
    info = tables[fmt].header["run_info"]
    assert info["humans"] == EE_HAND_HUMANS and info["objects"] == {}
    if fmt == "mcap":
        with open_recording(written[fmt]) as rec:
            assert json.loads(rec.metadata["run_info"]["humans"]) == EE_HAND_HUMANS


def test_recorder_adds_the_body_model_when_absent(sim: dict[str, Any]) -> None:
    bare = {"scenario": "ee_hand", "controller": "dsec"}
    plan = plan_run(_short(sim, 50), run_info=bare, urdf_text=sim["urdf"], bodies=sim["bodies"])
    assert plan.run_info["humans"] == EE_HAND_HUMANS and plan.run_info["objects"] == {}
    assert body_info(sim["bodies"]) == {"humans": EE_HAND_HUMANS, "objects": {}}
    # the caller's own entries are never replaced
    mine = {**bare, "humans": {"right_hand": {"region": "hand", "radius_m": 0.041}}}
    plan = plan_run(_short(sim, 50), run_info=mine, urdf_text=sim["urdf"], bodies=sim["bodies"])
    assert plan.run_info["humans"] == mine["humans"]


def test_campaign_run_info_lists_objects_apart(sim: dict[str, Any]) -> None:
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.physics.params import LawParams
    from dsec_replay.sim.campaign import run_info
    from dsec_replay.sim.runner import TrialRun
    from dsec_replay.sim.scenarios import build_inputs

    trial = build_inputs("guidance", sim["model"], load_body_model(), trial=0, seed=0)
    info = run_info(TrialRun(trial, "dsec", sim["result"]), LawParams(), sim["model"])
    assert info["humans"] == {
        "right_hand": {"region": "hand", "radius_m": 0.04, "capsule": False},
        "chest": {"region": "chest", "radius_m": 0.15, "capsule": False},
    }
    assert info["objects"] == {"dummy": {"radius_m": 0.20}}
    json.dumps(info)  # JSON-able as it is


def test_packaged_profile_agrees_with_the_scenarios() -> None:
    from dsec_replay.sim.scenarios import load_scenarios

    parts = {p.name: p for p in load_profile("ridgeback-6dof").humans}
    seen = 0
    for sid, spec in load_scenarios().items():
        for body in spec.get("body", []):
            if not body.get("region"):
                continue
            seen += 1
            assert body["name"] in parts, f"{sid}: body part {body['name']} not in the profile"
            part = parts[body["name"]]
            assert (part.region, part.radius_m) == (body["region"], pytest.approx(body["radius_m"], abs=1e-12)), (sid, body["name"])
    assert seen >= 6


# ----------------------------------------------------------------------------- precedence


@pytest.mark.parametrize("fmt", list(NAMES))
def test_agreeing_sources_give_no_warning(fmt: str, tables: dict[str, RunTable]) -> None:
    rt = tables[fmt]
    assert _provenance_warnings(rt) == []
    humans = rt.header["humans"]
    for name, want in EE_HAND_HUMANS.items():
        h = humans[name]
        assert (h["radius_m"], h["region"], h["radius_source"], h["region_source"]) == (want["radius_m"], want["region"], "run_info", "run_info")
        assert h["profile_radius_m"] == want["radius_m"]
    assert humans["left_hand"]["radius_source"] == "profile"  # not in this run's run info
    assert rt.human_parts()["right_hand"].radius_m == 0.04


def _disagreeing_profile(tmp_path: Path) -> Path:
    from importlib.resources import files

    text = files("dsec_replay.io").joinpath("data/ridgeback-6dof.toml").read_text(encoding="utf-8")
    text, n1 = re.subn(r'(name = "right_hand"\n(?:.*\n)*?radius_m = )[0-9.]+', r"\g<1>0.05", text, count=1)
    text, n2 = re.subn(r'(name = "chest"\nregion = )"chest"', r'\1"abdomen"', text, count=1)
    assert n1 == n2 == 1
    path = tmp_path / "other.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("fmt", list(NAMES))
def test_recording_wins_over_a_disagreeing_profile(fmt: str, written: dict[str, Path], tmp_path: Path) -> None:
    profile = load_profile(_disagreeing_profile(tmp_path))
    assert {p.name: p for p in profile.humans}["right_hand"].radius_m == 0.05
    rt = _table(written[fmt], profile)

    hand = rt.header["humans"]["right_hand"]
    assert (hand["radius_m"], hand["profile_radius_m"], hand["radius_source"]) == (0.04, 0.05, "run_info")
    (w,) = _part_warnings(rt, "right_hand")
    assert w == (
        "human part right_hand: the recording's run info gives radius 0.04 m (region hand), "
        "the profile 0.05 m: using the recording's"
    )
    chest = rt.header["humans"]["chest"]
    assert (chest["region"], chest["profile_region"], chest["region_source"]) == ("chest", "abdomen", "run_info")
    (w,) = _part_warnings(rt, "chest")
    assert "region chest" in w and "the profile abdomen" in w and "using the recording's" in w
    assert len(_provenance_warnings(rt)) == 2  # one per disagreeing part, nothing else

    parts = rt.human_parts()
    assert (parts["right_hand"].radius_m, parts["right_hand"].region) == (0.04, "hand")
    assert (parts["chest"].radius_m, parts["chest"].region) == (0.15, "chest")
    # the provenance survives the run table's Parquet round trip
    back = RunTable.load(rt.save(tmp_path / "rt.parquet"))
    assert back.header["humans"]["right_hand"]["radius_source"] == "run_info"
    assert back.human_parts()["right_hand"].radius_m == 0.04


def test_malformed_run_info_humans_fall_back_to_the_profile(sim: dict[str, Any], tmp_path: Path) -> None:
    info = {**sim["info"], "humans": {"right_hand": {"region": "hand", "radius_m": -0.1}, "chest": "big"}}
    path = write_run(_short(sim), tmp_path / "bad.mcap", "mcap", run_info=info, urdf_text=sim["urdf"], bodies=sim["bodies"])
    rt = _table(path)
    hand = rt.header["humans"]["right_hand"]
    assert (hand["radius_m"], hand["radius_source"], hand["region_source"]) == (0.04, "profile", "run_info")
    (w,) = _part_warnings(rt, "right_hand")
    assert "-0.1" in w and "using the profile's 0.04 m" in w
    chest = rt.header["humans"]["chest"]
    assert (chest["radius_m"], chest["radius_source"], chest["region_source"]) == (0.15, "profile", "profile")
    (w,) = _part_warnings(rt, "chest")
    assert "not an object" in w

    info = {**sim["info"], "humans": [1, 2]}
    path = write_run(_short(sim), tmp_path / "bad.bag", "bag", run_info=info, urdf_text=sim["urdf"], bodies=sim["bodies"])
    rt = _table(path)
    assert [w for w in rt.header["warnings"] if "'humans'" in w] == [
        "the recording's run info 'humans' is list, not an object: the profile's radii and regions are used"
    ]
    assert all(h["radius_source"] == "profile" for h in rt.header["humans"].values())


@pytest.mark.parametrize(
    "entry",
    [
        {"radius_m": math.nan},
        {"radius_m": math.inf},
        {"radius_m": 0.0},
        {"radius_m": "0.04"},
        {"radius_m": True},
        {"radius_m": None},
        {"region": "paw"},
        {"region": 7},
        {"capsule": "yes"},
        "0.04",
        None,
        [0.04],
    ],
)
def test_malformed_entries_never_raise(entry: Any) -> None:
    profile = load_profile("ridgeback-6dof")
    humans = {p.name: {"region": p.region, "radius_m": p.radius_m} for p in profile.humans}
    warnings: list[str] = []
    _apply_run_info_humans(humans, profile, {"humans": {"right_hand": entry}}, warnings)
    assert len(warnings) == 1 and warnings[0].startswith("human part right_hand:")
    assert (humans["right_hand"]["radius_m"], humans["right_hand"]["region"]) == (0.04, "hand")


@pytest.mark.parametrize("run_info", [None, "not json", {"scenario": "x"}, {"humans": {}}])
def test_no_run_info_humans_means_profile_silently(run_info: Any) -> None:
    profile = load_profile("ridgeback-6dof")
    humans = {p.name: {"region": p.region, "radius_m": p.radius_m} for p in profile.humans}
    warnings: list[str] = []
    _apply_run_info_humans(humans, profile, run_info, warnings)
    assert warnings == []
    assert {h["radius_source"] for h in humans.values()} == {"profile"}


def test_untracked_run_info_parts_are_reported() -> None:
    profile = load_profile("ridgeback-6dof")
    humans = {p.name: {"region": p.region, "radius_m": p.radius_m} for p in profile.humans}
    warnings: list[str] = []
    info = {"humans": {"right_hand": {"region": "hand", "radius_m": 0.04, "capsule": True}, "nose": {"region": "face", "radius_m": 0.02}}}
    _apply_run_info_humans(humans, profile, info, warnings)
    assert warnings == [
        "human part right_hand: the recording's run info describes a capsule, the profile a sphere: the profile's geometry is kept",
        "the recording's run info lists human parts the profile does not track (not analysed): nose",
    ]


# ----------------------------------------------------------------------------- controller state


def _on_controller_instants(rt: RunTable) -> np.ndarray:
    return ((rt.times_ns - START_NS) % 10_000_000) == 0


@pytest.mark.parametrize("fmt", list(NAMES))
def test_controller_state_damping_per_pair(fmt: str, sim: dict[str, Any], tables: dict[str, RunTable]) -> None:
    rt = tables[fmt]
    pairs = sim["result"].pairs
    frame = sim["result"].frame
    cs = rt.controller_state("damping_nspm")
    assert list(cs) == pairs
    on = _on_controller_instants(rt)
    t_rel = rt.times_ns[on] - START_NS
    assert on.sum() == len(frame.index[frame.index % 10_000_000 == 0])
    for p in pairs:
        assert cs[p].shape == (len(rt.frame),)
        np.testing.assert_allclose(cs[p][on], frame.loc[t_rel, f"d~{p}"].to_numpy(), rtol=0, atol=1e-9)
    assert max(float(np.nanmax(a)) for a in cs.values()) > 1.0  # the run does damp


@pytest.mark.parametrize("fmt", list(NAMES))
def test_new_controller_fields_round_trip(fmt: str, sim: dict[str, Any], written: dict[str, Path], tables: dict[str, RunTable]) -> None:
    rt = tables[fmt]
    pairs = sim["result"].pairs
    frame = sim["result"].frame
    on = _on_controller_instants(rt)
    t_rel = rt.times_ns[on] - START_NS
    for fld, pre in NEW_FIELDS.items():
        cs = rt.controller_state(fld)
        assert list(cs) == pairs
        for p in pairs:
            np.testing.assert_allclose(cs[p][on], frame.loc[t_rel, f"{pre}~{p}"].to_numpy(), rtol=0, atol=1e-9, err_msg=f"{fld} {p}")
    assert max(float(np.nanmax(a)) for a in rt.controller_state("p_damp_w").values()) > 0.0
    binding = np.concatenate([a[on] for a in rt.controller_state("binding").values()])
    assert set(np.unique(binding)) == {0.0, 1.0}
    assert "zero_filled" not in rt.header["run_info"]["recorder"]
    # the raw message carries the arrays (decoded from the definition embedded in the file)
    with open_recording(written[fmt]) as rec:
        m = list(rec.messages(["/dsec_controller/state"]))[42]
    t = m.log_time_ns - START_NS
    for fld, pre in NEW_FIELDS.items():
        np.testing.assert_array_equal(np.asarray(getattr(m.msg, fld)), frame.loc[t, [f"{pre}~{p}" for p in pairs]].to_numpy(dtype=float))


def test_frames_without_the_power_columns_still_record(sim: dict[str, Any], tmp_path: Path) -> None:
    old = _short(sim, drop=tuple(NEW_FIELDS.values()))
    path = write_run(old, tmp_path / "old.mcap", "mcap", run_info=sim["info"], urdf_text=sim["urdf"], bodies=sim["bodies"])
    with open_recording(path) as rec:
        m = next(iter(rec.messages(["/dsec_controller/state"])))
        assert np.asarray(m.msg.p_damp_w).tolist() == [0.0] * len(old.pairs)
        rt = build_run_table(rec, load_profile())
    assert rt.header["run_info"]["recorder"]["zero_filled"] == list(NEW_FIELDS)
    for fld in NEW_FIELDS:
        cs = rt.controller_state(fld)
        assert list(cs) == old.pairs and all(np.isnan(a).all() for a in cs.values())
    assert np.isfinite(rt.controller_state("damping_nspm")[old.pairs[0]]).any()

    partial = _short(sim)
    partial = SimResult(partial.frame.drop(columns=[f"pdamp~{old.pairs[1]}"]), partial.contacts, partial.pairs, None)
    with pytest.raises(UsageError, match=re.escape(old.pairs[1])):
        write_run(partial, tmp_path / "partial.mcap", "mcap", run_info=sim["info"], urdf_text=sim["urdf"], bodies=sim["bodies"])


def test_controller_state_edges(tables: dict[str, RunTable], tmp_path: Path) -> None:
    rt = tables["mcap"]
    with pytest.raises(KeyError, match="scalar"):
        rt.controller_state("kinetic_energy_j")
    with pytest.raises(KeyError, match="no array field"):
        rt.controller_state("dampign_nspm")
    assert RunTable(pd.DataFrame(index=pd.Index([0, 1], name="time_ns")), {}).controller_state("damping_nspm") == {}

    # another controller's message: labels from `pair_names`, fields as that message names them
    synth = pytest.importorskip("tests.synth_recordings")
    path = synth.write_recording(tmp_path / "synth.mcap", "mcap-ros2", synth.SynthSpec(duration_s=0.5))
    other = _table(path)
    cs = other.controller_state("damping")
    assert list(cs) == list(synth.PAIR_NAMES)
    second = cs[synth.PAIR_NAMES[1]]
    assert np.isfinite(second).any() and np.all(second[np.isfinite(second)] == 12.0)
    assert all(np.isnan(a).all() for a in other.controller_state("p_damp_w").values())  # field this message lacks
