"""A process's memory as Linux reports it in ``/proc/<pid>/status`` (the benchmarks' one reader).

``VmRSS`` (resident now), ``VmHWM`` (its peak: unlike ``ru_maxrss``, not carried over from the
parent across fork and exec), ``RssAnon`` / ``RssFile`` (anonymous and file-backed pages), in MB
(MiB). Empty where the process is gone or there is no /proc.
"""

from __future__ import annotations


def status_mb(pid: int | str = "self") -> dict[str, float]:
    """Every ``kB`` field of ``/proc/<pid>/status``, in MB."""
    out: dict[str, float] = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                parts = value.split()
                if len(parts) == 2 and parts[1] == "kB":
                    out[key] = int(parts[0]) / 1024
    except OSError:
        pass
    return out
