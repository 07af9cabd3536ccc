"""The project's one small error hierarchy.

Every error carries a one-line message and the process exit code the CLI maps it to.
Library code raises these (with ``from err`` when wrapping a lower-level exception);
the CLI prints ``str(err)`` on stderr and exits with ``err.exit_code``.

Exit codes (documented in the README):

* 0 -- success (possibly with warnings)
* 1 -- internal error (a bug: please report it)
* 2 -- usage error: bad option or parameter, bad configuration, output exists without --force
* 3 -- input that cannot be read: recording, URDF, profile or primitives file
* 4 -- ``audit --fail-on-violation`` found a contact outside the ISO/TS 15066 limits
* 130 -- interrupted (SIGINT); 143 -- terminated (SIGTERM): previous outputs intact, staging removed
"""

from __future__ import annotations

from typing import ClassVar

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INPUT = 3
EXIT_VIOLATION = 4


class DsecReplayError(Exception):
    """Base class: a one-line, user-facing message and an exit code."""

    exit_code: ClassVar[int] = EXIT_INTERNAL

    def __init__(self, message: str) -> None:
        # Keep messages to one line: the CLI prints them as-is.
        super().__init__(" ".join(str(message).split()))

    @property
    def message(self) -> str:
        return str(self)


class UsageError(DsecReplayError):
    """Bad option, parameter or configuration given by the user."""

    exit_code = EXIT_USAGE


class OutputExistsError(UsageError):
    """An output would overwrite an existing result and --force was not given."""


class InputError(DsecReplayError):
    """An input file (recording, URDF, profile, primitives) cannot be read."""

    exit_code = EXIT_INPUT


class ModelError(InputError):
    """A robot model (URDF or primitives sidecar) cannot be loaded or is inconsistent."""


class RecordingError(InputError):
    """A recording cannot be opened or decoded."""


class PhysicsError(UsageError):
    """Physics parameters that make no physical sense (negative mass, zero stiffness...)."""


class ViolationError(DsecReplayError):
    """An audit found a contact outside the limits (only with --fail-on-violation)."""

    exit_code = EXIT_VIOLATION


EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C): 128 + 2
EXIT_STDOUT_CLOSED = 141  # standard output closed by its reader (`| head`): as a shell reports SIGPIPE, 128 + 13
EXIT_TERMINATED = 143  # SIGTERM: 128 + 15


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like KeyboardInterrupt so staging folders and locks are cleaned up."""
