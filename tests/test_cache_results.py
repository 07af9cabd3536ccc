"""The per-run results cache (dsec_replay/batch/cache.py): every option that changes a result,
the files it names by content, the libraries, the environment and the collision meshes enter
the key or its check; damaged entries are recomputed."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

import dsec_replay
from dsec_replay.batch import cache as cache_mod
from dsec_replay.batch.cache import (
    Job,
    cache_key,
    dependencies_unchanged,
    load_cached,
    mesh_dependencies,
    metrics_schema_version,
    options_config,
    store,
)
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.params import LawParams

SHA = "c" * 64


def test_every_result_option_changes_the_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    files = {n: tmp_path / n for n in ("robot.urdf", "prims.toml", "cfg.toml", "profile.toml")}
    for f in files.values():
        f.write_text(f"# {f.name}\n")
    msgs = tmp_path / "msgs"
    msgs.mkdir()
    (msgs / "A.msg").write_text("float64 x\n")
    base = AnalyzeOptions(urdf=files["robot.urdf"], primitives=files["prims.toml"], config=files["cfg.toml"],
                          profile=str(files["profile.toml"]), msg_paths=(msgs,))  # fmt: skip
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)

    def key(options: AnalyzeOptions = base) -> str:
        return cache_key(SHA, options_config(options))

    variants = {
        "base": base, "law": replace(base, law=LawParams(e_max_j=20.0)), "controllers": replace(base, controllers=("dsec",)),
        "counterfactual": replace(base, counterfactual=False), "sensitivity": replace(base, sensitivity=False),
        "humans": replace(base, humans={"hand": (1.0, 0.0, 1.0)}), "base kind": replace(base, base="fixed"),
        "time base": replace(base, time_base="log"), "maps": replace(base, maps=("joint_states=/js",)),
        "armature": replace(base, armature={"j1": 0.1}), "impedance": replace(base, impedance={"k_npm": 100.0}),
        "task": replace(base, task={"kind": "guidance"}), "strict": replace(base, strict=True),
    }  # fmt: skip
    keys = {name: key(o) for name, o in variants.items()}
    for name, f in files.items():  # the same path, other content
        f.write_text(f"# {name} edited\n")
        keys[f"{name} content"] = key()
    (msgs / "A.msg").write_text("float32 x\n")
    keys["msg content"] = key()
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path))
    keys["ROS_PACKAGE_PATH"] = key()
    monkeypatch.setattr(cache_mod, "__version__", "9.9.9")
    keys["tool version"] = key()
    monkeypatch.setattr(cache_mod, "metrics_schema_version", lambda: 99)
    keys["schema"] = key()
    monkeypatch.setattr(cache_mod, "library_versions", lambda: {"pin": "0.0"})
    keys["libraries"] = key()
    monkeypatch.setitem(cache_mod._code_digests, None, "0" * 64)
    keys["code"] = key()
    assert len(set(keys.values())) == len(keys), [k for k in keys if list(keys.values()).count(keys[k]) > 1]


def test_library_versions_name_the_computing_libraries() -> None:
    versions = cache_mod.library_versions()
    assert set(versions) == set(cache_mod.RESULT_LIBRARIES)
    assert versions["numpy"] == __import__("numpy").__version__
    assert {"pin", "coal", "numba"} <= set(versions)


def _mesh_robot(tmp_path: Path) -> tuple[Path, Path]:
    pkg = tmp_path / "share" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    mesh = pkg / "meshes" / "link.stl"
    mesh.write_bytes(b"solid a\nendsolid a\n")
    urdf = pkg / "robot.urdf"
    urdf.write_text(
        "<robot name='r'><link name='base'/><link name='arm'><collision><geometry>"
        "<mesh filename='package://my_robot/meshes/link.stl'/></geometry></collision>"
        "<collision><geometry><mesh filename='meshes/link.stl'/></geometry></collision></link></robot>"
    )
    return urdf, mesh


def _job(tmp_path: Path) -> Job:
    folder = tmp_path / "runs" / "run-cccccccc"
    folder.mkdir(parents=True)
    return Job(tmp_path / "run.bag", SHA, "run-cccccccc", cache_key(SHA, {}), folder)


def test_a_changed_or_moved_mesh_invalidates_a_cached_result(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    urdf, mesh = _mesh_robot(tmp_path)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "share"))
    depends = mesh_dependencies(urdf.read_text(), str(urdf))
    assert [m["path"] for m in depends["meshes"]] == [str(mesh.resolve())] * 2
    assert all(m["sha256"] == cache_mod.input_sha256(mesh) for m in depends["meshes"])
    job = _job(tmp_path)
    metrics = {"schema_version": metrics_schema_version(), "sources": {}}
    store(job, metrics, {}, depends)
    assert load_cached(job) == metrics
    mesh.write_bytes(b"solid b\nendsolid b\n")  # the mesh edited in place
    assert load_cached(job) is None
    store(job, metrics, {}, mesh_dependencies(urdf.read_text(), str(urdf)))
    assert load_cached(job) == metrics
    mesh.rename(mesh.with_name("moved.stl"))  # no longer found
    assert load_cached(job) is None
    assert not dependencies_unchanged("garbage") and dependencies_unchanged({"urdf": None, "meshes": []})


def test_a_urdf_without_meshes_has_no_dependencies(tmp_path: Path) -> None:
    assert mesh_dependencies("<robot name='r'><link name='a'/></robot>", None) == {"urdf": None, "meshes": []}
    assert mesh_dependencies("<robot", None)["meshes"] == [] and mesh_dependencies(None, None)["meshes"] == []


@pytest.mark.parametrize("damage", ["metrics truncated", "key garbage", "metrics edited", "key of another config"])
def test_a_damaged_result_entry_is_a_miss(damage: str, tmp_path: Path) -> None:
    job = _job(tmp_path)
    metrics = {"schema_version": metrics_schema_version(), "sources": {"recorded": {"peak_n": 1.0}}}
    store(job, metrics, {})
    assert load_cached(job) == metrics
    metrics_file, key_file = job.folder / "metrics.json", job.folder / "cache_key.json"
    if damage == "metrics truncated":
        metrics_file.write_bytes(metrics_file.read_bytes()[:10])
    elif damage == "key garbage":
        key_file.write_text("[")
    elif damage == "metrics edited":
        metrics_file.write_text(metrics_file.read_text().replace("1.0", "2.0"))
    else:
        job = replace(job, key=cache_key(SHA, {"law": 1}))
    assert load_cached(job) is None
    record = json.loads(key_file.read_text()) if damage != "key garbage" else {}
    if record:
        assert record["tool_version"] == dsec_replay.__version__ and "libraries" in record
