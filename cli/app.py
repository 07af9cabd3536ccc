"""The Typer application and the process entry point ``dsec-replay``."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Annotated, Any

import typer

from dsec_replay import __version__
from dsec_replay.errors import EXIT_INTERNAL, EXIT_STDOUT_CLOSED, DsecReplayError
from dsec_replay_cli.console import StdoutClosed, silence_stdout, stdout_is_devnull

app = typer.Typer(
    name="dsec-replay",
    help=(
        "Offline replay of energy-based post-collision safety control (DSEC-Aware, BEC, "
        "fixed impedance) on ROS 1 / ROS 2 / MCAP recordings of mobile manipulators."
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"dsec-replay {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_version_callback,
            is_eager=True,
            help="Print the version and exit.",
        ),
    ] = False,
) -> None:
    """dsec-replay: how much energy did the robot carry towards each body part?"""


def map_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a command so a library error becomes one stderr line and its exit code.

    Applied to every registered command by :func:`_register_commands`, so commands (and
    ``CliRunner`` tests, which bypass :func:`main`) see the documented exit codes.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except DsecReplayError as err:
            typer.echo(f"dsec-replay: error: {err}", err=True)
            raise typer.Exit(err.exit_code) from None

    wrapper.__dsec_errors_mapped__ = True  # type: ignore[attr-defined]
    return wrapper


def _register_commands() -> None:
    from dsec_replay_cli import (
        analyze_cmd,
        audit_cmd,
        demo_cmd,
        inspect_cmd,
        report_cmd,
        simulate_cmd,
        sweep_cmd,
    )

    analyze_cmd.register(app)
    audit_cmd.register(app)
    report_cmd.register(app)
    demo_cmd.register(app)
    inspect_cmd.register(app)
    simulate_cmd.register(app)
    sweep_cmd.register(app)
    for info in app.registered_commands:
        if info.callback is not None and not getattr(info.callback, "__dsec_errors_mapped__", False):
            info.callback = map_errors(info.callback)


_register_commands()


def run(argv: list[str] | None = None) -> int:
    """Run the app without Typer's standalone handling; return the exit code.

    Library errors -> ``dsec-replay: error: ...`` and their exit code; usage errors of the
    command line -> one line naming the command's ``--help`` (exit 2); standard output closed by
    its reader -> exit 141, no line (``dsec_replay_cli.console``); anything else is a bug (exit 1,
    one line). Signals are handled by :func:`dsec_replay_cli.entry.main`.
    """
    try:
        rv = app(args=argv, standalone_mode=False)
    except DsecReplayError as err:
        typer.echo(f"dsec-replay: error: {err}", err=True)
        return err.exit_code
    except typer.TyperException as err:
        ctx = getattr(err, "ctx", None)
        if type(err).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help(), err=True)
            return 2
        where = f"; see '{ctx.command_path} --help'" if ctx is not None else ""
        message = " ".join(err.format_message().split())
        typer.echo(f"dsec-replay: error: {message}{where}", err=True)
        return int(getattr(err, "exit_code", 2)) or 2
    except typer.Abort:
        raise KeyboardInterrupt from None
    except (StdoutClosed, BrokenPipeError):  # the reader closed standard output (``| head``): quietly
        silence_stdout()
        return EXIT_STDOUT_CLOSED
    except SystemExit as exc:
        # Typer meeting a closed standard output itself (its Rich help: standard output pointed at
        # /dev/null; its Click echo: the streams wrapped) exits 1, which is this tool's code for a bug
        if exc.code == 1 and (type(sys.stdout).__name__ == "PacifyFlushWrapper" or stdout_is_devnull()):
            silence_stdout()
            return EXIT_STDOUT_CLOSED
        raise
    except Exception as err:
        typer.echo(f"dsec-replay: internal error (a bug, please report it): {type(err).__name__}: "
                   f"{' '.join(str(err).split())}", err=True)  # fmt: skip
        return EXIT_INTERNAL
    return rv if isinstance(rv, int) else 0


def main() -> None:
    """Console-script entry point (kept for ``python -m``): see :mod:`dsec_replay_cli.entry`."""
    from dsec_replay_cli.entry import main as entry_main

    entry_main()
