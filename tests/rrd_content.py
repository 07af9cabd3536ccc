"""What a ``.rrd`` file holds, for comparing two timelines (shared by the tests that write one)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any


def rrd_content(path: Path) -> dict[str, dict[str, list[Any]]]:
    """entity -> column -> values over the file's chunks (rerun's own ``RrdReader``), without the
    recording's wall-clock start time (which differs from run to run)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        for i, name in enumerate(batch.schema.names):
            if name == "rerun.controls.RowId" or name.endswith(":start_time"):
                continue
            out[chunk.entity_path][f"static:{name}" if chunk.is_static else name].extend(batch.column(i).to_pylist())
    return {k: dict(v) for k, v in out.items()}
