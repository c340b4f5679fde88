"""``ggconv``: the global options, the commands and ``batch`` in one parser, and :func:`main`, which
runs a command with its output folders locked and turns bad input into one ``error:`` line, exit 2."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .. import __version__
from ..errors import GGConvError
from ._common import EXIT_BAD_INPUT, Parser, interrupted_status, on_sigterm, reset_termination
from .batch import add_batch
from .commands import add_commands


def build_parser() -> argparse.ArgumentParser:
    """The ``ggconv`` parser: ``--version``, ``--threads``, ``--max-memory``, then one subcommand.

    Returns:
        The parser; its parsed namespace's ``run`` attribute is the command's handler.
    """
    parser = Parser(prog="ggconv", description="Generalized graph convolutions and G-GNNs on 3D meshes.")
    parser.add_argument("--version", action="version", version=f"ggconv {__version__}")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        metavar="N",
        help="torch CPU threads of the command (of each mesh's run, for batch) (default: one per "
        "core; on a machine shared with other jobs, fewer keep each from slowing the others)",
    )
    parser.add_argument(
        "--max-memory",
        metavar="SIZE",
        default=None,
        help="refuse (before allocating) any stage estimated to need more, e.g. 8G (default: the "
        "memory the system reports available)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    add_commands(sub)
    add_batch(sub)
    return parser


#: per command, the options naming what it writes, checked before any work (a result that cannot
#: be written should fail the command at once, not after training): "file", "dir", "parent" (a
#: folder written beside itself, then renamed) or "resume" (a run folder that must exist)
_OUTPUTS = {
    "render": [("out", "file")],
    "view": [("out", "file")],
    "noise": [("out", "file")],
    "denoise-train": [("model", "file")],
    "eigen-train": [("model", "file")],
    "field-data": [("out", "parent")],
    **{
        c: [("out", "dir"), ("resume", "resume")]
        for c in ("eigen", "reconstruct", "cmodes", "denoise", "field")
    },
}


def _check_outputs(args) -> None:
    from .._files import ensure_writable_dir, ensure_writable_file

    for attribute, kind in _OUTPUTS.get(args.command, []):
        path = getattr(args, attribute, None)
        if path is None:
            continue
        if kind == "resume" and not Path(path).is_dir():
            raise GGConvError(f"nothing to resume: {path} is not a folder")
        if kind == "file":
            ensure_writable_file(path)
        else:  # only looked at: a command refused for its options leaves no folder behind
            ensure_writable_dir(Path(path).parent if kind == "parent" else path, create=False)


def _use_threads(n: int) -> int:
    """Run torch on ``n`` threads; returns the count it had."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    return before


def main(argv: list[str] | None = None) -> int:
    """Run one ``ggconv`` command line in this process.

    Args:
        argv: the arguments after ``ggconv`` (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0, :data:`EXIT_BAD_INPUT` (2) after one ``error:`` line on stderr, or 130 /
        143 after Ctrl-C / SIGTERM (the results so far written). ``--threads`` and
        ``--max-memory`` hold for this command only.
    """
    import signal
    import threading

    reset_termination()
    parser = build_parser()
    in_main_thread = threading.current_thread() is threading.main_thread()  # where handlers can be set
    previous = signal.signal(signal.SIGTERM, on_sigterm) if in_main_thread else None
    memory_limit = os.environ.get("GGCONV_MAX_MEMORY")
    threads = None
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 0
        if args.max_memory is not None:
            from .._memory import parse_size

            parse_size(args.max_memory)
            os.environ["GGCONV_MAX_MEMORY"] = args.max_memory  # read by every stage, batch workers too
        if args.threads is not None:
            if args.threads < 1:
                raise GGConvError(f"--threads must be >= 1, got {args.threads}")
            if args.command != "batch":  # batch's go to its meshes' runs
                threads = _use_threads(args.threads)
        _check_outputs(args)
        from .._files import lock_scope

        with lock_scope():  # the output folders a command locks are held until it returns
            return args.run(args)
    except GGConvError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a file the command's own checks could not foresee: a full disk, say
        from .._files import NO_SPACE, write_failure

        where = exc.filename if exc.filename is not None else "a file"
        message = write_failure(where, exc) if exc.errno in NO_SPACE else f"{where}: {exc.strerror or exc}"
        print(f"error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return interrupted_status()
    finally:
        if threads is not None:  # --threads holds for this command only
            import torch

            torch.set_num_threads(threads)
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
        if memory_limit is None:  # --max-memory holds for this command only
            os.environ.pop("GGCONV_MAX_MEMORY", None)
        else:
            os.environ["GGCONV_MAX_MEMORY"] = memory_limit


def run() -> None:
    """The ``ggconv`` command: :func:`main` on the command line's arguments, in a process whose
    large allocations use huge pages and whose OpenMP threads wait passively (:mod:`ggconv._startup`)."""
    from .._startup import exec_as_command

    exec_as_command(sys.argv[1:])
    raise SystemExit(main())
