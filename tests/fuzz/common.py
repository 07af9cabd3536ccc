"""Shared parts of the fuzz harnesses: the accepted-outcome contract, temp files, seeds, the runner.

Contract (docs/fuzzing.md): each input either parses, or the entry point raises a
:class:`dsec_replay.errors.DsecReplayError` (one-line message). Any other exception escapes
:func:`guarded` and is a finding (atheris reports it as a crash, the pytest run fails).
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REGRESSIONS = Path(__file__).resolve().parent / "regressions"
#: Largest input fed to a harness (bytes): the contract's "< 64 kB input".
MAX_INPUT_BYTES = 64 * 1024

if str(ROOT) not in sys.path:  # runnable as ``python tests/fuzz/fuzz_x.py``
    sys.path.insert(0, str(ROOT))

_TMP: Path | None = None


def scratch(name: str) -> Path:
    """A per-process scratch path (reused across inputs; on /dev/shm when it exists)."""
    global _TMP
    if _TMP is None:
        base = "/dev/shm" if os.path.isdir("/dev/shm") else None
        _TMP = Path(tempfile.mkdtemp(prefix="dsec-fuzz-", dir=base))
        atexit.register(shutil.rmtree, _TMP, True)
    return _TMP / name


def write(name: str, data: bytes) -> Path:
    path = scratch(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


#: Largest Python allocation peak one input may cause (a 64 kB input that declares a 2 GiB
#: record must not allocate it: the buffer is virtual memory, so libFuzzer's -rss_limit_mb
#: does not see it; traced with tracemalloc when ``DSEC_FUZZ_TRACE_ALLOC=1``).
MAX_ALLOC_BYTES = 256 * 2**20


def guarded(fn: Callable[[], object]) -> None:
    """Run one entry point: a DsecReplayError is an accepted outcome, anything else escapes."""
    import tracemalloc

    from dsec_replay.errors import DsecReplayError

    tracing = tracemalloc.is_tracing()
    if tracing:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
    try:
        fn()
    except DsecReplayError as err:
        if "\n" in str(err):
            raise AssertionError(f"error message is not one line: {err!r}") from err
    if tracing:
        peak = tracemalloc.get_traced_memory()[1] - base
        if peak > MAX_ALLOC_BYTES:
            raise AssertionError(f"one input allocated {peak / 2**20:.0f} MiB at peak")


def regression_inputs(parser: str) -> Iterator[Path]:
    """The committed crashing inputs of one parser (replayed by tests/test_fuzz.py)."""
    folder = REGRESSIONS / parser
    if folder.is_dir():
        yield from sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))


def run_atheris(
    one_input: Callable[[bytes], None],
    seeds: Callable[[], list[bytes]],
    instrument: list[str],
    prime: Callable[[], object] = lambda: None,
) -> None:
    """``python tests/fuzz/fuzz_x.py [libFuzzer flags] [CORPUS_DIR]``: seed corpus written to
    a fresh folder when no corpus folder is given."""
    import atheris

    args = list(sys.argv)
    if not any(not a.startswith("-") for a in args[1:]):
        corpus = Path(tempfile.mkdtemp(prefix="dsec-fuzz-corpus-"))
        for i, s in enumerate(seeds()):
            (corpus / f"seed{i:03d}").write_bytes(s)
        args.append(str(corpus))
    if not any(a.startswith("-max_len") for a in args):
        args.append(f"-max_len={MAX_INPUT_BYTES}")
    if not any(a.startswith("-timeout") for a in args):
        args.append("-timeout=5")
    if not any(a.startswith("-rss_limit_mb") for a in args):
        args.append("-rss_limit_mb=2048")
    # Coverage instrumentation of our code and the parsing libraries (imported here first: the
    # harness modules import dsec_replay lazily, inside their functions).
    with atheris.instrument_imports(include=instrument):
        for mod in instrument:
            __import__(mod)
        prime()
    if os.environ.get("DSEC_FUZZ_TRACE_ALLOC") == "1":
        import tracemalloc

        tracemalloc.start()
    atheris.Setup(args, one_input)
    atheris.Fuzz()
