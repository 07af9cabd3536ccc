"""The timeline's warm worker (dsec_replay/render/timeline_worker.py) and the tape of rerun calls
it plays (dsec_replay/render/rerun_tape.py): the recorded calls made on a stand-in module give
what direct calls give; the file the worker writes reads back, with rerun's own reader, as the
file written directly; a worker that is gone or cannot import rerun leaves the timeline to the
caller, with the same file."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.render import timeline_worker as tw
from dsec_replay.render.rerun_tape import Tape, play
from dsec_replay.render.timeline import write_timeline
from tests.rrd_content import rrd_content

pytest.importorskip("rerun")



class _Module:
    """A stand-in for a module: classes whose calls log themselves, results with methods."""

    def __init__(self) -> None:
        self.calls: list[Any] = []
        module = self

        class Thing:
            def __init__(self, *args: Any, **kwargs: Any) -> None:
                self.args, self.kwargs = args, kwargs
                module.calls.append(("Thing", args, kwargs))

            @staticmethod
            def columns(**kwargs: Any) -> Thing:
                return Thing("columns", **kwargs)

            def partition(self, counts: Any) -> tuple[str, Any, Any]:
                module.calls.append(("partition", self.args, list(counts)))
                return ("partitioned", self.args, list(counts))

        self.Thing = Thing
        self.CONSTANT = "constant"


def test_played_calls_are_the_direct_calls() -> None:
    """Attribute chains, calls on results, results (and a constant) nested in lists, tuples,
    dicts and keyword arguments, numpy arrays: the same calls with the same values, in order,
    after a pickle round trip of the tape."""

    def program(rr: Any) -> None:
        a = rr.Thing(1, "x", values=np.arange(3.0))
        cols = rr.Thing.columns(positions=np.ones((2, 3)), labels=["p", "q"])
        parts = cols.partition(np.array([1, 1]))
        rr.Thing([a, (cols, {"k": parts})], flag=rr.CONSTANT, many=[a] * 3)

    direct = _Module()
    program(direct)
    tape = Tape()
    program(tape.rerun)
    played = _Module()
    play(pickle.loads(pickle.dumps(tape.ops, protocol=5)), played)
    assert len(played.calls) == len(direct.calls) == 4

    def norm(v: Any) -> Any:  # the made objects by what they were made of
        if isinstance(v, (direct.Thing, played.Thing)):
            return ("Thing", norm(v.args), norm(v.kwargs))
        if isinstance(v, (list, tuple)):
            return [type(v).__name__, *(norm(x) for x in v)]
        if isinstance(v, dict):
            return {k: norm(x) for k, x in v.items()}
        if isinstance(v, np.ndarray):
            return ("array", v.tolist())
        return v

    assert norm(played.calls) == norm(direct.calls)
    last_args = played.calls[-1][1][0]
    assert isinstance(last_args[0], played.Thing) and last_args[1][1]["k"][0] == "partitioned"
    assert played.calls[-1][2]["flag"] == "constant"
    with pytest.raises(TypeError, match="truth value"):
        bool(tape.rerun.Thing())


@pytest.fixture(scope="module")
def analysis(quickstart_analysis: Any) -> Any:
    return quickstart_analysis  # (tests/conftest.py)


@pytest.fixture(scope="module")
def direct(analysis: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return rrd_content(write_timeline(analysis, tmp_path_factory.mktemp("direct") / "timeline.rrd", analysis.primitives))


def test_the_worker_writes_the_direct_file(analysis: Any, direct: dict[str, Any], tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """Written by the worker (this process records, never calling rerun), twice in a row: the
    content of the file written directly."""
    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    with tw.TimelineWorker() as worker:
        assert worker.running
        import dsec_replay.render.timeline as timeline

        def no_rerun_here(*a: Any, **k: Any) -> None:
            raise AssertionError("the calls were made here, not in the worker")

        monkeypatch.setattr(timeline, "_send_tracked_humans", _recording_only(timeline._send_tracked_humans, no_rerun_here))
        for k in range(2):
            path = write_timeline(analysis, tmp_path / f"t{k}.rrd", analysis.primitives, worker=worker)
            assert rrd_content(path) == direct
    assert not list(tmp_path.glob(".t*.tmp"))


def _recording_only(fn: Any, fail: Any) -> Any:
    """``fn``, failing when it is given the real rerun module instead of a tape."""

    def wrapped(rr: Any, *args: Any) -> Any:
        if type(rr).__name__ == "module":
            fail()
        return fn(rr, *args)

    return wrapped


def test_a_gone_worker_leaves_the_timeline_to_the_caller(analysis: Any, direct: dict[str, Any], tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    worker = tw.TimelineWorker()
    assert worker._proc is not None
    worker._proc.kill()
    worker._proc.join()
    path = write_timeline(analysis, tmp_path / "t.rrd", analysis.primitives, worker=worker)
    assert rrd_content(path) == direct
    worker.close()
    assert not worker.running


def test_a_worker_without_rerun_answers_with_its_failure(analysis: Any, direct: dict[str, Any], tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """The worker's rerun import failing is an answer (an error), not a hang; the caller writes."""
    import builtins

    real_import = builtins.__import__

    def failing(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "rerun":
            raise ImportError("no rerun in this test's worker")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    monkeypatch.setattr(builtins, "__import__", failing)
    worker = tw.TimelineWorker()  # forked with the failing import
    monkeypatch.setattr(builtins, "__import__", real_import)
    with pytest.raises(tw.TimelineWorkerError, match="no rerun"):
        worker.play([])
    path = write_timeline(analysis, tmp_path / "t.rrd", analysis.primitives, worker=worker)
    assert rrd_content(path) == direct
    worker.close()


def test_no_worker_on_one_cpu_or_when_disabled(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tw, "usable_cpus", lambda: 1)
    assert not tw.TimelineWorker().running
    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    assert not tw.TimelineWorker(enabled=False).running
    with pytest.raises(tw.TimelineWorkerError):
        tw.TimelineWorker(enabled=False).play([])


def test_write_run_with_the_worker_writes_the_same_timeline(analysis: Any, direct: dict[str, Any], tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """Through ``write_run`` (the timeline's forked child records, the worker plays)."""
    import dsec_replay.render.timeline as timeline
    from dsec_replay.run_folder import write_run

    def no_rerun_here(*a: Any, **k: Any) -> None:
        raise AssertionError("the calls were made with rerun, not played by the worker")

    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    monkeypatch.setattr(timeline, "_send_tracked_humans", _recording_only(timeline._send_tracked_humans, no_rerun_here))
    with tw.TimelineWorker() as worker:
        write_run(analysis, tmp_path / "out", command="t", fork=True, timeline_worker=worker)
    assert rrd_content(tmp_path / "out" / "timeline.rrd") == direct


def test_a_child_dead_mid_tape_neither_hangs_nor_reuses_the_worker(analysis: Any, direct: dict[str, Any],
                                                                    tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """The timeline's child dies halfway through sending its tape: the parent writes the timeline
    itself, without the worker (whose pipe is left mid-message), the same file."""
    import os

    from dsec_replay import overlap
    from dsec_replay.run_folder import write_run

    parent = os.getpid()
    real_write = os.write

    def cut(fd: int, data: Any) -> int:
        if os.getpid() != parent:  # the child: part of the tape's arrays, then gone
            real_write(fd, bytes(memoryview(data)[:100]))
            os._exit(0)
        return real_write(fd, data)

    monkeypatch.setattr(tw, "usable_cpus", lambda: 2)
    monkeypatch.setattr(overlap.os, "write", cut)
    with tw.TimelineWorker() as worker:
        used: list[Any] = []
        real_play = tw.TimelineWorker.play
        monkeypatch.setattr(tw.TimelineWorker, "play", lambda self, ops: (used.append(os.getpid()), real_play(self, ops)))
        write_run(analysis, tmp_path / "out", command="t", fork=True, timeline_worker=worker)
        assert parent not in used  # the parent's own timeline did not go through the worker
    monkeypatch.setattr(overlap.os, "write", real_write)
    assert rrd_content(tmp_path / "out" / "timeline.rrd") == direct
