"""Many runs: discovery, manifest and tags, cache, the local executor and the batch report.

``discover`` finds recordings, ``manifest`` gives each run its group keys and task kind,
``cache`` keeps one ``metrics.json`` per run, ``runner`` analyzes them (process pool, progress
events), ``report`` orchestrates ``dsec-replay report``. The statistics are
:mod:`dsec_replay.metrics.tables`; the renderers :mod:`dsec_replay.render.tables` and
:mod:`dsec_replay.render.batch_figures`. Nothing here imports the analysis at module level.
"""

from dsec_replay.batch.report import (
    DEFAULT_GROUP_BY,
    OUTPUT_FILES,
    BatchReport,
    aggregate,
    build_report,
    write_tables,
)

__all__ = ["DEFAULT_GROUP_BY", "OUTPUT_FILES", "BatchReport", "aggregate", "build_report", "write_tables"]
