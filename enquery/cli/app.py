"""The ``enquery`` Typer app; command modules register on it."""

from __future__ import annotations

import shlex
import sys

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="EnQuery: ensemble queries for preference alignment of navigation policies.")


@app.callback()
def _root() -> None:
    """EnQuery: ensemble queries for preference alignment of navigation policies."""


def command_line() -> str:
    """The command as typed, for cards."""
    return "enquery " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def main() -> None:
    app()
