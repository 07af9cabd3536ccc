"""The user's robot: a Panda recording analyzed and audited with its own URDF and meshes."""

from __future__ import annotations

import json
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from dsec_replay_cli.app import app

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
BAG = SHARED / "panda_objecttracking" / "joint_states.bag"
URDF = SHARED / "robots" / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
ARM_LINKS = [f"panda_link{i}" for i in range(1, 8)]
OPTS = ["--urdf", str(URDF), "--base", "fixed", "--human", "right_hand=0.45,0.1,0.5"]
runner = CliRunner()

pytestmark = pytest.mark.shared_data


def _need() -> None:
    if not (BAG.exists() and URDF.exists()):
        pytest.skip(f"public recordings absent ({SHARED} is not laid out here)")


def test_panda_run_uses_every_arm_mesh_and_matches_coal(tmp_path: Path) -> None:
    _need()
    out = tmp_path / "a"
    res = runner.invoke(app, ["analyze", str(BAG), "--out", str(out), "--no-rerun", *OPTS])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["model"]["primitives_source"] == "urdf+meshes"
    meshes = {p["link"] for p in m["model"]["primitives"] if p["shape"] == "meshhull"}
    assert set(ARM_LINKS) <= meshes
    geometry = {g["link"]: g for g in m["model"]["geometry"]}
    assert all(geometry[lk]["geometry"] == ["mesh"] for lk in ARM_LINKS)
    assert any("panda_link8" in w and "no collision geometry" in w for w in m["warnings"])
    # the part --human places is not "without data", a fixed base needs no base pose
    absent = [w for w in m["warnings"] if w.startswith("human parts without data")]
    assert absent and "right_hand" not in absent[0].split(": ", 1)[1].split(", ")
    assert not any("no base pose" in w for w in m["warnings"])
    import pandas as pd

    pairs = pd.read_parquet(out / "pairs.parquet")
    # an independent distance: Pinocchio's own geometry model of the URDF, coal on the mesh BVH
    model = pin.buildModelFromUrdf(str(URDF))
    gmodel = pin.buildGeomFromUrdf(model, str(URDF), pin.GeometryType.COLLISION, package_dirs=[str(SHARED / "robots")])
    gdata = pin.GeometryData(gmodel)
    data = model.createData()
    robot = pd.read_parquet(out / "robot.parquet")
    row = robot.iloc[len(robot) // 2]
    q = np.array([row[f"q_{j}"] if f"q_{j}" in row else 0.0 for j in list(model.names)[1:]])
    pin.forwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, gmodel, gdata)
    sphere = coal.Sphere(0.05)
    for link in ARM_LINKS:
        gid = next(i for i, g in enumerate(gmodel.geometryObjects) if g.name.startswith(link))
        res_c = coal.DistanceResult()
        tf = gdata.oMg[gid]
        coal.distance(gmodel.geometryObjects[gid].geometry, coal.Transform3s(tf.rotation, tf.translation), sphere,
                      coal.Transform3s(np.eye(3), np.array([0.45, 0.1, 0.5])), coal.DistanceRequest(), res_c)  # fmt: skip
        ours = pairs[(pairs["pair"] == f"{link}_0~right_hand") & (pairs["time_ns"] == row["time_ns"])]["distance_m"]
        # the hull contains the mesh: never farther, and these Panda meshes are convex (within 0.1 mm)
        assert float(ours.iloc[0]) <= res_c.min_distance + 1e-6
        assert float(ours.iloc[0]) == pytest.approx(res_c.min_distance, abs=1e-4), link


def test_panda_run_is_audited_with_the_same_options(tmp_path: Path) -> None:
    _need()
    out = tmp_path / "au"
    res = runner.invoke(app, ["audit", str(BAG), "--out", str(out), *OPTS])
    assert res.exit_code in (0, 4), res.output
    doc = json.loads((out / "audit.json").read_text())
    assert "--urdf" in doc["command"] and "--base fixed" in doc["command"]


def test_a_panda_run_on_the_default_model_says_what_to_add(tmp_path: Path) -> None:
    _need()
    res = runner.invoke(app, ["analyze", str(BAG), "--out", str(tmp_path / "b"), "--human", "right_hand=0.45,0.1,0.5"])
    assert res.exit_code == 3
    assert "--urdf" in res.output and "--base fixed" in res.output
