"""The commands' Rich console: a reader that closes standard output (``| head``) ends the command quietly.

Rich's own console turns a closed standard output into ``SystemExit(1)``, which is this tool's
code for a bug. :class:`Console` raises :class:`StdoutClosed` instead, which
:func:`dsec_replay_cli.app.run` maps to :data:`dsec_replay.errors.EXIT_STDOUT_CLOSED` (141, what a
shell reports for a program ended by SIGPIPE) without a line on stderr: what was printed is what
the reader took, and the command's files were written before its table was printed.
"""

from __future__ import annotations

import os
import sys

from rich.console import Console as RichConsole


class StdoutClosed(Exception):
    """Standard output was closed by its reader."""


def silence_stdout() -> None:
    """Point standard output at /dev/null (nothing more reaches the closed pipe, and the exit's
    flush does not fail again)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def stdout_is_devnull() -> bool:
    """Whether standard output's file descriptor is /dev/null (where Rich points it once its
    reader has closed it)."""
    try:
        return os.path.samestat(os.fstat(sys.stdout.fileno()), os.stat(os.devnull))
    except (OSError, ValueError, AttributeError):
        return False


class Console(RichConsole):
    """:class:`rich.console.Console`, with a closed standard output raising :class:`StdoutClosed`."""

    def on_broken_pipe(self) -> None:
        self.quiet = True
        silence_stdout()
        raise StdoutClosed
