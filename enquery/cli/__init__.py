"""The ``enquery`` command line: thin commands that parse arguments and call the library.

``main`` installs its Ctrl-C handler before it imports anything heavy (torch, pybullet, the
command modules): an interrupt from the moment enquery's code runs (about 40 ms after the
interpreter starts) is one line and exit code 130, never a
traceback. ``enquery.cli.app`` (the Typer app, with every command registered) loads on access;
the error boundary and the helpers the commands share are in ``enquery.cli.common``.
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any

COMMAND_MODULES = ("align", "core", "explain", "pipeline", "reward", "train")


def _interrupted_while_starting(signum: int, frame: Any) -> None:
    sys.stderr.write("\ninterrupted before the command started; nothing was written\n")
    sys.stderr.flush()
    os._exit(130)


def load_app() -> Any:
    """The Typer app with every command module registered on it."""
    import importlib

    from enquery.cli.common import app

    for name in COMMAND_MODULES:
        importlib.import_module(f"enquery.cli.{name}")
    return app


def main() -> None:
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started with Ctrl-C ignored (nohup &)
        load_app()()
        return
    previous = signal.signal(signal.SIGINT, _interrupted_while_starting)
    try:
        app = load_app()
    finally:
        # From here Ctrl-C is a KeyboardInterrupt again: the error boundary turns it into one
        # line and exit code 130 after the command's own clean-up ran.
        signal.signal(signal.SIGINT, previous if callable(previous) else signal.default_int_handler)
    app()


def __getattr__(name: str) -> Any:
    if name == "app":
        return load_app()
    if name in COMMAND_MODULES:
        import importlib

        return importlib.import_module(f"enquery.cli.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["COMMAND_MODULES", "load_app", "main"]
