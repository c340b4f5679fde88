"""The ``ggconv`` command line: parse, load the inputs, call a task, print (docs/tasks.md).

Bad input is one ``error:`` line on stderr and exit status 2. The only layer with lazy imports: torch
and the tasks load once a command runs, so ``ggconv --help`` stays fast."""

from ._common import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED
from .main import build_parser, main, run

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "build_parser", "main", "run"]
