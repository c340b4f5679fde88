"""What the commands share: exit statuses, the parser that turns a usage error into one
``error:`` line, the real-valued option type, the interrupted run's status and the load warnings."""

from __future__ import annotations

import argparse
import math
import sys

from ..errors import GGConvError

EXIT_BAD_INPUT = 2
#: a run stopped by Ctrl-C or SIGTERM (after writing what it had): 128 + the signal, as shells report it
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
_terminated = False


def on_sigterm(signum, frame):
    """SIGTERM becomes the Ctrl-C path (KeyboardInterrupt): training stops after its epoch and
    writes its results, and an atomic write in progress removes its temporary file, where the
    default handler would kill the process mid-write."""
    global _terminated
    _terminated = True
    raise KeyboardInterrupt


def reset_termination() -> None:
    """Forget an earlier SIGTERM (a new command starts)."""
    global _terminated
    _terminated = False


def interrupted_status() -> int:
    """:data:`EXIT_TERMINATED` after a SIGTERM, else :data:`EXIT_INTERRUPTED`."""
    return EXIT_TERMINATED if _terminated else EXIT_INTERRUPTED


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one ``error:`` line (exit 2) instead of a usage dump."""

    def error(self, message):
        raise GGConvError(f"{message} (see '{self.prog} --help')")


def finite_float(text: str) -> float:
    """The type of every real-valued option: a finite number (nan and inf never reach a run)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def exit_status(interrupted: bool, resume_dir=None) -> int:
    """0, or :data:`EXIT_INTERRUPTED` with a line on stderr saying what was kept, so that a script
    can tell an interrupted run from a finished one."""
    if not interrupted:
        return 0
    how = f"; resume with --resume {resume_dir}" if resume_dir is not None else ""
    print(f"interrupted: the results so far are written{how}", file=sys.stderr)
    return interrupted_status()


def warn(mesh) -> None:
    """What loading repaired (welded, dropped), one ``warning:`` line each on stderr."""
    for message in mesh.warnings:
        print(f"warning: {message}", file=sys.stderr)
