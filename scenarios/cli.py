"""The ``eyesim`` command line. Errors become one message and exit code 2, never a traceback.

The commands live in ``cli_single`` (one scenario or run) and ``cli_batch`` (many runs on the
batch engine); importing them registers them on ``cli_common.app``.
"""

from __future__ import annotations

import sys

from rich.markup import escape

from . import cli_batch, cli_single  # noqa: F401  (registers the commands)
from .cli_common import DESIGNS, app, err_console  # noqa: F401  (DESIGNS: the default designs)
from .runfolder import RUN_ERRORS


def main() -> None:
    """Console entry point: library errors become a message and exit code 2 (usage errors get
    theirs from the parser)."""
    try:
        app()
    except RUN_ERRORS as exc:
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}")
        sys.exit(2)
