"""Start-up: ``dsec-replay --help`` and ``inspect`` import nothing heavy, and ``inspect`` reads
counts and rates from the index without decoding a payload (``--stamps`` decodes)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
RECORDINGS = sorted(p for p in FIXTURES.iterdir() if p.suffix in (".bag", ".mcap") or p.is_dir()) if FIXTURES.is_dir() else []
HEAVY = ("pinocchio", "coal", "matplotlib", "rerun", "pandas", "pyarrow", "scipy", "jinja2")
#: ``inspect`` reads recordings (numpy, rosbags, mcap) but builds no model, table or figure.
INSPECT_HEAVY = HEAVY


def _modules_after(code: str) -> set[str]:
    """Top-level module names imported by ``code`` in a fresh interpreter."""
    probe = f"{code}\nimport sys, json\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})  # fmt: skip
    return set(json.loads(res.stdout.strip().splitlines()[-1]))


def test_app_import_is_light() -> None:
    loaded = _modules_after("import dsec_replay_cli.app")
    assert "typer" in loaded and "dsec_replay_cli" in loaded  # the probe does see imports
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_help_output_and_imports() -> None:
    code = (
        "import contextlib, io\nfrom dsec_replay_cli.app import run\nbuf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n    code = run(['--help'])\nassert code == 0 and 'inspect' in buf.getvalue()\n"
    )  # fmt: skip
    loaded = _modules_after(code)
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


@pytest.mark.skipif(not RECORDINGS, reason="no bundled fixtures")
def test_inspect_imports_no_model_or_figures() -> None:
    fixture = next(p for p in RECORDINGS if p.suffix == ".bag")
    code = (
        "import contextlib, io, json\nfrom dsec_replay_cli.app import run\nbuf = io.StringIO()\n"
        f"with contextlib.redirect_stdout(buf):\n    code = run(['inspect', '--json', {str(fixture)!r}])\n"
        "assert code == 0 and json.loads(buf.getvalue())['files'][0]['error'] is None\n"
    )  # fmt: skip
    loaded = _modules_after(code)
    assert "rosbags" in loaded  # it did read the bag
    assert not loaded & set(INSPECT_HEAVY), sorted(loaded & set(INSPECT_HEAVY))


def test_light_constants_match_their_sources() -> None:
    """The copies kept so that ``--help`` need not import the simulator / the batch package."""
    from dsec_replay.batch.report import DEFAULT_GROUP_BY
    from dsec_replay.options import CONTROLLERS
    from dsec_replay.sim.engine import CONTROLLERS as ENGINE_CONTROLLERS
    from dsec_replay_cli import report_cmd

    assert CONTROLLERS == ENGINE_CONTROLLERS
    assert report_cmd.DEFAULT_GROUP_BY == DEFAULT_GROUP_BY


def _no_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    from rosbags.typesys.store import Typestore

    from dsec_replay.io import readers

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a payload was decoded")

    monkeypatch.setattr(Typestore, "deserialize_cdr", refuse)
    monkeypatch.setattr(Typestore, "deserialize_ros1", refuse)
    monkeypatch.setattr(readers.FileRecording, "messages", refuse)


def _reference(path: Path) -> dict[str, list[int]]:
    """Per topic the log times read by rosbags' AnyReader (raw messages, not deserialized)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[int]] = {}
    with AnyReader([path]) as reader:
        for conn, t, _raw in reader.messages():
            out.setdefault(conn.topic, []).append(int(t))
    return {k: sorted(v) for k, v in out.items()}


@pytest.mark.skipif(not RECORDINGS, reason="no bundled fixtures")
@pytest.mark.parametrize("path", RECORDINGS, ids=[p.name for p in RECORDINGS])
def test_inspect_counts_and_rates_from_the_index_without_decoding(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dsec_replay.io.inspect import period_stats
    from dsec_replay_cli.app import app

    ref = _reference(path)
    _no_decoding(monkeypatch)
    res = CliRunner().invoke(app, ["inspect", "--json", str(path)])
    assert res.exit_code == 0, (res.stderr, res.exception)
    rep = json.loads(res.stdout)["files"][0]
    assert rep["stamps"] is False and rep["skew"] == {}
    topics = {t["topic"]: t for t in rep["topics"]}
    assert {k: t["count"] for k, t in topics.items()} == {k: len(v) for k, v in ref.items()}
    assert {k: t["decoded"] for k, t in topics.items()} == {k: len(v) for k, v in ref.items()}
    for name, times in ref.items():
        want = period_stats(times)
        t = topics[name]
        assert t["rate_source"] == "log", name
        for key in ("rate_hz", "jitter_ms", "max_gap_s"):
            assert t[key] == (None if want[key] is None else pytest.approx(want[key], rel=1e-12)), (name, key)


@pytest.mark.skipif(not RECORDINGS, reason="no bundled fixtures")
def test_stamps_decodes_and_keeps_the_counts() -> None:
    from dsec_replay_cli.app import app

    path = next(p for p in RECORDINGS if p.suffix == ".mcap")
    fast = json.loads(CliRunner().invoke(app, ["inspect", "--json", str(path)]).stdout)["files"][0]
    slow = json.loads(CliRunner().invoke(app, ["inspect", "--json", "--stamps", str(path)]).stdout)["files"][0]
    assert slow["stamps"] is True and slow["skew"]["/joint_states"]["used"] == "header"
    assert [(t["topic"], t["count"], t["decoded"]) for t in fast["topics"]] == [
        (t["topic"], t["count"], t["decoded"]) for t in slow["topics"]
    ]
    by_topic = {t["topic"]: t for t in slow["topics"]}
    assert by_topic["/joint_states"]["rate_source"] == "header" and by_topic["/cmd_vel"]["rate_source"] == "log"


@pytest.mark.skipif(not RECORDINGS, reason="no bundled fixtures")
@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_cut_short_file_falls_back_to_reading_the_chunks(suffix: str, tmp_path: Path) -> None:
    """A file without a usable index is read chunk by chunk (still no decoding needed); its log
    times equal those of the decoded messages."""
    from dsec_replay.io.readers import open_recording

    src = next(p for p in RECORDINGS if p.suffix == suffix)
    cut = tmp_path / src.name
    data = src.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    with open_recording(cut) as rec:
        assert rec.health.recovered
        topics = sorted(t for t, i in rec.topics.items() if i.decodable)
        fast = rec.log_times(topics)
        assert rec.log_time_sources == ["scan"]
        decoded: dict[str, list[int]] = {}
        for m in rec.messages(topics=topics):
            decoded.setdefault(m.topic, []).append(m.log_time_ns)
    assert fast == {k: sorted(v) for k, v in decoded.items()} and sum(map(len, fast.values())) > 100


@pytest.mark.skipif(not RECORDINGS, reason="no bundled fixtures")
def test_index_log_times_equal_the_decoded_ones() -> None:
    from dsec_replay.io.readers import open_recording

    for path in RECORDINGS:
        with open_recording(path) as rec:
            topics = sorted(rec.topics)
            fast = rec.log_times(topics)
            assert set(rec.log_time_sources) == {"index"}, path.name
            decoded: dict[str, list[int]] = {}
            for m in rec.messages(topics=topics):
                decoded.setdefault(m.topic, []).append(m.log_time_ns)
        assert fast == {k: sorted(v) for k, v in decoded.items()}, path.name


def test_the_exit_runs_the_exit_handlers_and_joins_threads(tmp_path: Path) -> None:
    """The entry point exits without the interpreter's teardown, after what the interpreter would
    have run: the exit handlers, every non-daemon thread joined, the streams flushed."""
    marker = tmp_path / "thread-done"
    code = (
        "import atexit, sys, threading, time\n"
        "from dsec_replay_cli import entry\n"
        "atexit.register(lambda: print('exit handler ran'))\n"
        f"threading.Thread(target=lambda: (time.sleep(0.5), open({str(marker)!r}, 'w').close())).start()\n"
        "sys.argv = ['dsec-replay', 'inspect', '--help']\n"
        "entry.main()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "inspect" in out.stdout and out.stdout.rstrip().endswith("exit handler ran")
    assert marker.exists()
    bad = subprocess.run([sys.executable, "-c", code.replace("'inspect', '--help'", "'inspect', 'no-such-file'")],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert bad.returncode == 3 and "no-such-file" in bad.stderr and "exit handler ran" in bad.stdout


def test_under_a_profiler_the_interpreter_exits_as_usual(tmp_path: Path) -> None:
    """A profiler's or tracer's wrapper writes after ``main`` returns: then ``main`` ends with
    ``SystemExit`` (the interpreter's own exit), not ``os._exit``."""
    code = (
        "import sys\n"
        "from dsec_replay_cli import entry\n"
        "if sys.argv[1] == 'profiled': sys.setprofile(lambda *a: None)\n"
        "sys.argv = ['dsec-replay', '--help']\n"
        "try:\n"
        "    entry.main()\n"
        "except SystemExit as exc:\n"
        "    sys.setprofile(None)\n"
        "    print('returned to the wrapper', exc.code)\n"
    )
    for mode, returned in (("profiled", True), ("plain", False)):
        out = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        assert ("returned to the wrapper 0" in out.stdout) is returned, mode


@pytest.mark.parametrize("args", [["inspect", "fixtures/guidance_dsec_t000.mcap"], ["--help"], ["inspect", "--help"],
                                  ["demo"]], ids=["inspect", "help", "command-help", "demo"])  # fmt: skip
def test_standard_output_closed_by_its_reader_ends_quietly_with_141(args: list[str]) -> None:
    """``dsec-replay ... | head`` where the reader has gone before the first line: no traceback, no
    error line, exit 141 (as a shell reports SIGPIPE), not 1 (a bug): the command's own Rich
    tables, Typer's Rich help and Click's echo alike."""
    if not (ROOT / args[-1]).exists() and args[-1].endswith(".mcap"):
        pytest.skip("fixtures missing: run `make fixtures`")
    proc = subprocess.Popen([sys.executable, "-m", "dsec_replay_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""
