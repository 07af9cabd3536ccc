"""The batch runner's scaling measures (dsec_replay/batch/runner.py): the largest recording
first, BLAS / OpenMP threads capped per worker, the column cache used on a law change."""

from __future__ import annotations

import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from dsec_replay.batch import runner
from dsec_replay.batch.runner import input_size, limit_threads, run_batch, worker_threads
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.params import LawParams

ROOT = Path(__file__).resolve().parents[1]


def _blas_threads() -> tuple[int, str | None]:
    from threadpoolctl import threadpool_info

    blas = [i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"]
    return (blas[0] if blas else 1), os.environ.get("OPENBLAS_NUM_THREADS")


def test_worker_threads_fill_the_cores_no_more() -> None:
    cores = len(os.sched_getaffinity(0))
    assert worker_threads(1) == cores
    assert worker_threads(cores) == 1
    assert worker_threads(4 * cores) == 1
    assert all(w * worker_threads(w) <= max(cores, w) for w in range(1, 9))


def test_a_pool_worker_is_capped_by_its_initializer() -> None:
    pytest.importorskip("threadpoolctl")
    with ProcessPoolExecutor(1, initializer=limit_threads, initargs=(1,)) as pool:
        threads, env = pool.submit(_blas_threads).result()
    assert threads == 1 and env == "1"


def test_the_largest_recording_runs_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sizes = {"small.bag": 10, "large.bag": 1000, "middle.bag": 100}
    for name, n in sizes.items():
        (tmp_path / name).write_bytes(b"x" * n)
    folder = tmp_path / "bag_folder"
    folder.mkdir()
    (folder / "a.db3").write_bytes(b"x" * 500)
    (folder / "b.db3").write_bytes(b"x" * 300)
    assert input_size(folder) == 800
    order: list[str] = []

    def fake(path: str, options: AnalyzeOptions, *rest: Any) -> tuple[dict[str, Any], float, str, dict[str, Any]]:
        order.append(Path(path).name)
        return {"schema_version": 2, "input": {"path": path}}, 0.0, "", {"urdf": None, "meshes": []}

    monkeypatch.setattr(runner, "analyze_one", fake)
    paths = [tmp_path / "small.bag", folder, tmp_path / "large.bag", tmp_path / "middle.bag"]
    results = run_batch(paths, AnalyzeOptions(), tmp_path / "out")
    assert order == ["large.bag", "bag_folder", "middle.bag", "small.bag"]
    assert [r.path for r in results] == paths  # results stay in the given order


def test_a_law_change_reuses_the_columns_and_matches_a_fresh_run(tmp_path: Path) -> None:
    src = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
    if not src.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    rec = tmp_path / "run.bag"
    shutil.copy(src, rec)
    options = AnalyzeOptions(counterfactual=False, sensitivity=False, rerun=False)
    [first] = run_batch([rec], options, tmp_path / "out")
    assert first.columns == "stored" and (tmp_path / "out" / "runs" / first.name / "columns").is_dir()
    other = AnalyzeOptions(counterfactual=False, sensitivity=False, rerun=False, law=LawParams(e_max_j=2.0))
    [cached] = run_batch([rec], other, tmp_path / "out")
    assert not cached.cached and cached.columns == "hit"
    [fresh] = run_batch([rec], other, tmp_path / "fresh", columns_cache=False)
    assert fresh.columns == "" and fresh.metrics == cached.metrics
    assert not (tmp_path / "fresh" / "runs" / fresh.name / "columns").exists()
