"""The short (CI) fuzz run of every byte-parsing entry point, and the regression replays.

Each harness of ``tests/fuzz/`` exposes ``one_input(data: bytes)`` that enforces the contract
(docs/fuzzing.md): the parser returns, or raises a ``DsecReplayError`` with a one-line message;
anything else fails the test. Inputs: hypothesis' random bytes plus seeded mutations of real
recording / file bytes (flipped bits, overwritten integers such as 2^31 - 1 lengths, cut ends,
inserted and deleted spans). Deterministic (``derandomize=True``, no example database). The
crashing inputs found by the long atheris runs are committed under ``tests/fuzz/regressions/``
and replayed here. The atheris harnesses themselves need ``atheris`` (the ``test`` extra).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz import fuzz_cdr, fuzz_mcap, fuzz_metadata, fuzz_ros1, fuzz_toml, fuzz_urdf, seeds
from tests.fuzz.common import MAX_ALLOC_BYTES, MAX_INPUT_BYTES, REGRESSIONS, ROOT, regression_inputs

HARNESSES: dict[str, tuple[Callable[[bytes], None], Callable[[], list[bytes]]]] = {
    "ros1": (fuzz_ros1.one_input, seeds.ros1_seeds),
    "mcap": (fuzz_mcap.one_input, seeds.mcap_seeds),
    "cdr": (fuzz_cdr.one_input, fuzz_cdr.seeds),
    "metadata": (fuzz_metadata.one_input, seeds.metadata_seeds),
    "urdf": (fuzz_urdf.one_input, seeds.urdf_seeds),
    "toml": (fuzz_toml.one_input, fuzz_toml.seeds),
}
#: A hang is an input that takes longer than this (the contract: < 5 s for < 64 kB).
DEADLINE_S = 5.0
#: Integers a mutation writes over 4 or 8 bytes (lengths, counts, offsets).
_BIG = (0, 1, 0x7F, 0xFF, 0x7FFF_FFFF, 0x8000_0000, 0xFFFF_FFFF)

def _settings(max_examples: int) -> settings:
    return settings(
        max_examples=max_examples,
        derandomize=True,
        database=None,
        deadline=DEADLINE_S * 1000,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


@st.composite
def mutated(draw: st.DrawFn, pool: list[bytes]) -> bytes:
    """A seed with 1-4 edits: bit flip, integer overwrite, cut, inserted or deleted span."""
    buf = bytearray(draw(st.sampled_from(pool)))
    for _ in range(draw(st.integers(1, 4))):
        if not buf:
            break
        at = draw(st.integers(0, len(buf) - 1))
        kind = draw(st.sampled_from(("flip", "int32", "int64", "cut", "insert", "delete")))
        if kind == "flip":
            buf[at] ^= 1 << draw(st.integers(0, 7))
        elif kind in ("int32", "int64"):
            n = 4 if kind == "int32" else 8
            value = draw(st.sampled_from(_BIG)) % (1 << (8 * n))
            buf[at : at + n] = value.to_bytes(n, "little")
        elif kind == "cut":
            del buf[at:]
        elif kind == "insert":
            buf[at:at] = draw(st.binary(min_size=1, max_size=16))
        else:
            del buf[at : at + draw(st.integers(1, 64))]
    return bytes(buf[:MAX_INPUT_BYTES])


def _timed(one_input: Callable[[bytes], None], data: bytes, memory: bool = True) -> None:
    """One input under the contract's time bound and (``memory``) its allocation bound (Python
    allocations, traced: this slows the parsers 2-10x, so the random-bytes runs skip it)."""
    if not memory:
        t0 = time.perf_counter()
        one_input(data)
        took = time.perf_counter() - t0
        assert took < DEADLINE_S, f"{len(data)} bytes took {took:.1f} s (hang)"
        return
    tracing = tracemalloc.is_tracing()
    if not tracing:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    try:
        one_input(data)
    finally:
        took = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] - base
        if not tracing:
            tracemalloc.stop()
    assert took < DEADLINE_S, f"{len(data)} bytes took {took:.1f} s (hang)"
    assert peak < MAX_ALLOC_BYTES, f"{len(data)} bytes allocated {peak / 2**20:.0f} MiB at peak"


# Examples per parser: the recording readers are the slow ones (~20-50 ms an input, 2-3x that
# with the allocations traced). The mutated seeds (where 2^31 lengths are written) are traced.
_MUTATIONS = {"ros1": 150, "mcap": 150, "cdr": 300, "metadata": 60, "urdf": 200, "toml": 150}
_RANDOM = {"ros1": 50, "mcap": 50, "cdr": 200, "metadata": 50, "urdf": 100, "toml": 150}


@pytest.mark.parametrize("parser", sorted(HARNESSES))
def test_mutated_seeds(parser: str) -> None:
    one_input, make_seeds = HARNESSES[parser]
    pool = make_seeds()
    assert pool, "no seeds"
    one_input(pool[0])  # warm-up: imports and caches outside the timed inputs

    @_settings(_MUTATIONS[parser])
    @given(mutated(pool))
    def run(data: bytes) -> None:
        _timed(one_input, data)

    run()


@pytest.mark.parametrize("parser", sorted(HARNESSES))
def test_random_bytes(parser: str) -> None:
    one_input, make_seeds = HARNESSES[parser]
    one_input(make_seeds()[0])  # warm-up

    @_settings(_RANDOM[parser])
    @given(st.binary(max_size=4096))
    def run(data: bytes) -> None:
        _timed(one_input, data, memory=False)

    run()


@pytest.mark.parametrize("parser", sorted(HARNESSES))
def test_seeds_parse(parser: str) -> None:
    """The unmutated seeds go through the harness (a harness that rejects everything would
    make the fuzzing pointless: checked by the recordings decoding their messages)."""
    one_input, make_seeds = HARNESSES[parser]
    pool = make_seeds()
    one_input(pool[0])  # warm-up
    for data in pool:
        _timed(one_input, data)


def test_seed_recordings_are_readable() -> None:
    """The recording seeds are real recordings: the reader finds their messages."""
    from dsec_replay.io.readers import open_recording
    from tests.fuzz.common import write

    for name, data in (("s.bag", seeds.recording("ros1-bag")), ("s.mcap", seeds.recording("mcap-ros2"))):
        with open_recording(write(name, data)) as rec:
            assert sum(1 for _ in rec.messages()) == sum(t.count for t in rec.topics.values()) > 0


REGRESSION_CASES = [(p.parent.name, p) for parser in sorted(HARNESSES) for p in regression_inputs(parser)]


@pytest.mark.parametrize(("parser", "path"), REGRESSION_CASES, ids=[f"{a}/{p.name}" for a, p in REGRESSION_CASES])
def test_regressions(parser: str, path: Path) -> None:
    """Every crash the long runs found, replayed against the fixed parser."""
    one_input, make_seeds = HARNESSES[parser]
    one_input(make_seeds()[0])  # warm-up
    _timed(one_input, path.read_bytes())


def test_regression_folders_are_known() -> None:
    if REGRESSIONS.is_dir():
        assert {p.name for p in REGRESSIONS.iterdir() if p.is_dir()} <= set(HARNESSES)


@pytest.mark.parametrize("parser", ["toml"])
def test_atheris_harness_runs(parser: str, tmp_path: Path) -> None:
    """The atheris entry point of a harness works (a few runs; skipped without atheris)."""
    pytest.importorskip("atheris", reason="atheris not installed (pip install -e '.[test]')")
    script = ROOT / "tests" / "fuzz" / f"fuzz_{parser}.py"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for i, data in enumerate(HARNESSES[parser][1]()):
        (corpus / f"seed{i}").write_bytes(data)
    proc = subprocess.run(
        [sys.executable, str(script), "-atheris_runs=30", str(corpus)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Done 30 in" in proc.stderr, proc.stderr[-2000:]
