"""The replays' per-step inputs read ahead of time (sim/replay_time.py, sim/compiled.py): the same
numbers as the per-step calls they replace."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.metrics.completion import Target
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.compiled import log_frame, path_grid
from dsec_replay.sim.counterfactual import inputs_from_run_table, replay
from dsec_replay.sim.engine import SimConfig, Simulator
from dsec_replay.sim.replay_time import TrackPath
from dsec_replay.sim.runner import region_table

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _track_path() -> TrackPath:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.02, 0.05, 40))  # irregular samples, starting after 0
    track = rng.normal(size=(40, 3))
    return TrackPath(t, track, np.gradient(track, t, axis=0))


def test_track_path_on_a_grid_is_its_per_step_calls() -> None:
    path = _track_path()
    # before the first sample, on samples exactly, between them, past the end
    times = np.concatenate([np.arange(2500) * 1e-3, path.t_s, [path.t_s[-1] + 1.0]])
    pos, vel = path.sample(times)
    for k, tt in enumerate(times.tolist()):
        p, v = path(tt)
        assert pos[k].tolist() == p.tolist() and vel[k].tolist() == v.tolist(), tt
    assert np.all(vel[times > path.t_s[-1]] == 0.0)


def test_path_grid_only_for_paths_that_sample() -> None:
    path = _track_path()
    grid = path_grid([path, path], 100, 1e-3)
    assert grid is not None and grid[0].shape == (101, 2, 3)
    assert grid[0][37, 1].tolist() == path(37 * 1e-3)[0].tolist()
    assert path_grid([path, lambda tt: path(tt)], 100, 1e-3) is None
    empty = path_grid([], 100, 1e-3)  # a run without bodies: an empty grid
    assert empty is not None and empty[0].shape == (101, 0, 3)


def test_log_frame_is_the_frame_of_the_logged_rows() -> None:
    rows = np.random.default_rng(0).normal(size=(50, 4))
    rows[:, 0] = np.arange(50) * 1e-3
    columns = ["time_ns", "a", "b", "c"]
    old = pd.DataFrame(rows, columns=columns)
    old["time_ns"] = np.round(old["time_ns"].to_numpy() * 1e9).astype(np.int64)
    pd.testing.assert_frame_equal(log_frame(rows, columns), old.set_index("time_ns"), check_exact=True)


def test_float_columns_are_the_frame_columns_without_a_series_each() -> None:
    """``spec.float_columns``: each column's values as ``frame[name].to_numpy(dtype=float)`` gives
    them; on a log frame (one float block) views of its memory; a frame of mixed dtypes gives its
    columns converted (booleans, integers, numbers held as objects) and leaves the text out."""
    from dsec_replay.sim.spec import float_columns

    rows = np.random.default_rng(1).normal(size=(30, 4))
    rows[:, 0] = np.arange(30) * 1e-3
    frame = log_frame(rows, ["time_ns", "E~a", "Ebar~a", "fc~a"])
    cols = float_columns(frame)
    assert list(cols) == list(frame.columns)
    for name, values in cols.items():
        np.testing.assert_array_equal(values, frame[name].to_numpy(dtype=float))
        assert np.shares_memory(values, rows)
    mixed = pd.DataFrame({"x": [1.5, 2.5], "flag": [True, False], "n": [3, 4], "name": ["u", "v"],
                          "boxed": pd.Series([1.0, 2.0], dtype=object)})  # fmt: skip
    cols = float_columns(mixed)
    assert list(cols) == ["x", "flag", "n", "boxed"]
    np.testing.assert_array_equal(cols["boxed"], [1.0, 2.0])
    np.testing.assert_array_equal(cols["flag"], [1.0, 0.0])
    assert cols["n"].dtype == np.float64


def _guidance() -> tuple[object, RobotModel, Target]:
    path = FIXTURES / "guidance_dsec_t000.mcap"
    if not path.exists():
        pytest.skip(f"{path.name} missing: regenerate the fixtures with `make fixtures`")
    rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
    model = RobotModel.default()
    end = rt.frame[["ee_x", "ee_y", "ee_z"]].dropna().to_numpy()[-1] if "ee_x" in rt.frame else None
    xyz = (0.0, 0.0, 0.0) if end is None else (float(end[0]), float(end[1]), float(end[2]))
    return rt, model, Target(xyz, 0.05, None, "test")


def test_sampled_paths_and_shared_inputs_replay_as_before() -> None:
    """A synchronized replay on sampled paths equals one on per-step path calls (the old loop);
    replays sharing the recorded inputs equal a replay alone (a fresh operator's clock each)."""
    rt, model, target = _guidance()
    body, prims = load_body_model(), default_primitives()
    alone = replay(rt, model, prims, body, ["dsec"], target=target, synchronize=True, sustained=True)[0]  # type: ignore[arg-type]
    shared = replay(rt, model, prims, body, ["fi", "dsec"], target=target, synchronize=True, sustained=True)[1]  # type: ignore[arg-type, list-item]
    pd.testing.assert_frame_equal(shared.frame, alone.frame, check_exact=True)

    inputs = inputs_from_run_table(rt, model, body, prims, synchronize=True, sustained=True)  # type: ignore[arg-type]
    inputs = dataclasses.replace(inputs, duration_s=2.0)
    per_step = dataclasses.replace(
        inputs, bodies=[dataclasses.replace(b, path=lambda tt, p=b.path: p(tt)) for b in inputs.bodies]
    )
    assert path_grid([b.path for b in per_step.bodies], 10, 1e-3) is None
    law = LawParams()

    def run(inp: object) -> pd.DataFrame:
        sim = Simulator(model, prims, SimConfig(controller="dsec", law=law), region_table(body, law, model.total_mass_kg))
        return sim.run(inp).frame  # type: ignore[arg-type]

    fresh = inputs_from_run_table(rt, model, body, prims, synchronize=True, sustained=True)  # type: ignore[arg-type]
    pd.testing.assert_frame_equal(run(dataclasses.replace(fresh, duration_s=2.0)), run(per_step), check_exact=True)


def test_held_samples_repeat_the_previous_one() -> None:
    """The goal and the intent force hold their value while a body part is at the tool: the
    vectorized index equals the loop ``x[i] = x[i - 1] where held[i]`` (the first sample its own)."""
    from dsec_replay.sim.counterfactual import _held_index

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(0, 60))
        held = rng.random(n) < 0.5
        x = rng.normal(size=(n, 3))
        loop = x.copy()
        for i in range(1, n):
            if held[i]:
                loop[i] = loop[i - 1]
        assert np.array_equal(x[_held_index(held)], loop)
