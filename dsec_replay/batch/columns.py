"""The cache of extracted columns: a recording's aligned run table, kept next to its results.

``report`` reads and aligns every recording before its physics (``load`` in the progress
lines). That work depends on the recording and the *reading* options only, so a batch re-run
with other law parameters, controllers or body-part options reuses it:
``<out>/runs/<name>-<sha8>/columns/<key16>.parquet`` (the run table as written by
:meth:`dsec_replay.io.runtable.RunTable.save`: columns, header and URDF in one Parquet file) and
``<key16>.json`` (the full key, the Parquet file's sha256 and the reading options, for people).

The key (:func:`columns_key`) is the sha256 of: the recording's digest; the reading options
(:func:`dsec_replay.batch.cache.reading_config`: the profile by name or by file content, the ``--map`` items, the
``--urdf`` file's content, the time base, the message-definition folders' ``.msg``/``.idl``
content); the tool version; the digest of the code that reads (:data:`READ_CODE`); the run
table's schema version; and the libraries' versions. Any change gives another key, hence a miss.

An entry is trusted only when its JSON names the same key and the Parquet bytes hash to the
recorded sha256 and parse; anything else (a partial, damaged or edited file) is a miss and the
entry is rewritten. Both files are written through a temporary file renamed into place, the
JSON last, so concurrent writers of one entry (two report processes, two workers) never leave a
file half written. Caching is best effort: a cache folder that cannot be written (e.g. a Dask
worker without write access to ``--out``) only costs the re-read.

Why own code: a Parquet file per run table is what pyarrow offers; what is ours is the key and
the check. The run table round-trips exactly (columns, dtypes, int64-ns index and header), which
``tests/test_cache_columns.py`` checks against a fresh read on every fixture format.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay import __version__
from dsec_replay.batch.cache import code_sha256, input_sha256, library_versions, reading_config
from dsec_replay.outputs import atomic_write

if TYPE_CHECKING:
    from dsec_replay.io.runtable import RunTable
    from dsec_replay.loading import ReadTable
    from dsec_replay.options import AnalyzeOptions

#: The code that produces a run table (relative to the ``dsec_replay`` package): its digest is
#: part of the key. The physics and the simulator are not (they never change the columns).
READ_CODE = ("io/", "physics/", "model/data/", "loading.py", "errors.py")


def columns_key(sha256: str, reading: Mapping[str, Any]) -> str:
    """sha256 (hex) of the input digest, the reading options, the tool version, the reading
    code's digest, the run table's schema version and the libraries' versions."""
    from dsec_replay.io.runtable import SCHEMA_VERSION

    record = {"input_sha256": sha256, "reading": reading, "tool_version": __version__,
              "read_code_sha256": code_sha256(READ_CODE), "run_table_schema_version": SCHEMA_VERSION,
              "libraries": library_versions()}  # fmt: skip
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class CachedRecording:
    """What the analysis uses of an opened recording, rebuilt from a cached run table's header."""

    path: Path
    format: str
    health: Any = field(default=None)


def _recording_of(rt: RunTable, path: Path) -> CachedRecording:
    from dsec_replay.io.recording import Health

    h = rt.header.get("health") or {}
    health = Health(indexed=bool(h.get("indexed", True)), truncated=bool(h.get("truncated", False)),
                    recovered=bool(rt.header.get("recovered", h.get("recovered", False))),
                    recovered_messages=h.get("recovered_messages"), damage_offset=h.get("damage_offset"),
                    skipped_chunks=int(h.get("skipped_chunks") or 0))  # fmt: skip
    return CachedRecording(path, str((rt.header.get("source") or {}).get("format", "unknown")), health)


def _parse(raw: bytes) -> RunTable | None:
    """The run table in Parquet bytes written by ``RunTable.save``, or None (not one)."""
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from dsec_replay.io.runtable import RunTable

    try:
        table = pq.read_table(pa.BufferReader(raw))
        meta = table.schema.metadata or {}
        header = json.loads(meta[b"dsec_replay.header"])
        urdf = meta.get(b"dsec_replay.urdf")
        frame = table.to_pandas()
    except (OSError, ValueError, KeyError, pa.ArrowException):
        return None
    frame.index = pd.Index(np.asarray(frame.index, dtype=np.int64), name="time_ns")
    return RunTable(frame, header, urdf.decode() if urdf is not None else None)


class ColumnCache:
    """The column cache of one recording: ``folder`` (``<out>/runs/<name>-<sha8>/columns``)."""

    def __init__(self, folder: Path, sha256: str | None = None) -> None:
        self.folder = Path(folder)
        #: the recording's digest when the caller knows it already (else computed on read)
        self.sha256 = sha256
        #: what the last :meth:`read` did: ``hit``, ``miss`` or ``stored``/``unwritable`` (a miss)
        self.last = ""

    def _files(self, key: str) -> tuple[Path, Path]:
        return self.folder / f"{key[:16]}.parquet", self.folder / f"{key[:16]}.json"

    def load(self, key: str) -> RunTable | None:
        """The cached run table under ``key``, or None (absent, another key, damaged)."""
        table_file, key_file = self._files(key)
        try:
            stored = json.loads(key_file.read_text())
            if not isinstance(stored, dict) or stored.get("key") != key:
                return None
            raw = table_file.read_bytes()
        except (OSError, ValueError):
            return None
        if stored.get("parquet_sha256") != hashlib.sha256(raw).hexdigest():
            return None
        return _parse(raw)

    def store(self, key: str, rt: RunTable, reading: Mapping[str, Any]) -> bool:
        """Write the entry (Parquet, then its JSON); False when the folder cannot be written."""
        table_file, key_file = self._files(key)
        tmp: str | None = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{table_file.name}.", dir=self.folder)
            os.close(fd)
            rt.save(Path(tmp))
            raw = Path(tmp).read_bytes()
            os.chmod(tmp, 0o644)
            os.replace(tmp, table_file)
            record = {"key": key, "parquet_sha256": hashlib.sha256(raw).hexdigest(), "reading": dict(reading),
                      "tool_version": __version__}  # fmt: skip
            atomic_write(key_file, json.dumps(record, indent=2, sort_keys=True) + "\n")
        except OSError:
            return False
        finally:
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)
        return True

    def read(self, paths: list[Path], options: AnalyzeOptions) -> tuple[Any, RunTable]:
        """A :data:`dsec_replay.loading.ReadTable`: the cached run table, or read and store it."""
        from dsec_replay.loading import read_run_table

        if len(paths) != 1:  # a multi-file run: not cached (report analyzes one file per run)
            self.last = "miss"
            return read_run_table(paths, options)
        reading = reading_config(options)
        key = columns_key(self.sha256 or input_sha256(paths[0]), reading)
        cached = self.load(key)
        if cached is not None:
            self.last = "hit"
            return _recording_of(cached, paths[0]), cached
        recording, rt = read_run_table(paths, options)
        self.last = "stored" if self.store(key, rt, reading) else "unwritable"
        return recording, rt


def cached_reader(folder: Path, sha256: str | None = None) -> ReadTable:
    """``analyze_recording(..., read=cached_reader(folder))``: run tables through the cache
    (``sha256``: the recording's digest, when known)."""
    return ColumnCache(folder, sha256).read
