"""``report --executor dask``: the same batch on a dask.distributed cluster (a LocalCluster on
loopback here) gives byte-identical per-run metrics to the local process pool (issue 11 goal 5)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dsec_replay.batch.runner import run_batch
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.params import LawParams
from dsec_replay_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
FILES = ("ee_hand_bec_t000.bag", "ee_hand_dsec_t000.bag")
runner = CliRunner()


@pytest.fixture(scope="module")
def cluster():  # type: ignore[no-untyped-def]
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as lc:  # fmt: skip
        yield lc


def test_dask_batch_is_byte_identical_to_the_local_one(cluster, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    if not all((ROOT / "fixtures" / f).exists() for f in FILES):
        pytest.skip("fixtures missing: run `make fixtures`")
    recs = tmp_path / "recs"
    recs.mkdir()
    for f in FILES:
        shutil.copy(ROOT / "fixtures" / f, recs / f)
    paths = sorted(recs.iterdir())
    options = AnalyzeOptions(counterfactual=False, sensitivity=False, rerun=False)
    local = run_batch(paths, options, tmp_path / "local", jobs=2)
    remote = run_batch(paths, options, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address)
    assert [r.name for r in remote] == [r.name for r in local] and not any(r.cached for r in remote)
    for r in local:
        a = (tmp_path / "local" / "runs" / r.name / "metrics.json").read_bytes()
        b = (tmp_path / "dask" / "runs" / r.name / "metrics.json").read_bytes()
        assert a == b
    # the workers stored the run tables: another law on the cluster reads none of the recordings
    assert all(r.columns == "stored" for r in remote)
    other = AnalyzeOptions(counterfactual=False, sensitivity=False, rerun=False, law=LawParams(e_max_j=2.0))
    again = run_batch(paths, other, tmp_path / "dask", executor="dask", scheduler=cluster.scheduler_address)
    assert all(r.columns == "hit" and not r.cached for r in again)
    fresh = run_batch(paths, other, tmp_path / "fresh", jobs=2, columns_cache=False)
    assert [r.metrics for r in again] == [r.metrics for r in fresh]
    res = runner.invoke(app, ["report", str(recs), "--out", str(tmp_path / "cli"), "--no-counterfactual",
                              "--executor", "dask", "--scheduler", cluster.scheduler_address])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert (tmp_path / "cli" / "table.md").is_file()


def test_dask_without_scheduler_or_unreachable_is_a_usage_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed", reason="dask.distributed is not installed")
    import dsec_replay.batch.runner as runner_module

    monkeypatch.setattr(runner_module, "CONNECT_TIMEOUT_S", 2.0)  # a refused port: no need to wait 20 s
    rec = ROOT / "fixtures" / FILES[0]
    for extra in ([], ["--scheduler", "tcp://127.0.0.1:1"]):
        res = runner.invoke(app, ["report", str(rec), "--out", str(tmp_path / "o"), "--no-counterfactual",
                                  "--executor", "dask", *extra])  # fmt: skip
        assert res.exit_code == 2, res.output
        assert "dsec-replay: error:" in res.output
