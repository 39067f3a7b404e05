"""The ``enquery`` Typer app; command modules register on it."""

from __future__ import annotations

import dataclasses
import functools
import shlex
import sys
from collections.abc import Callable
from typing import Any, TypeVar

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


def default(cls: type, name: str) -> Any:
    """The default of a config dataclass's field: the CLI's only source of defaults."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    raise AttributeError(f"{cls.__name__} has no field {name!r} with a default")


# Commands that take ``--section.field VALUE`` config overrides after their own options.
OVERRIDABLE: dict[str, Any] = {"allow_extra_args": True, "ignore_unknown_options": True}

OVERWRITE_HELP = "Replace an existing artefact of the same kind at --out (never anything else)."

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(fn: F) -> F:
    """A command whose input errors (bad files, folders, configs; all name what is wrong) end
    in one ``error: ...`` line and exit code 2 instead of a traceback."""
    from enquery.checkpoints.folder import CheckpointError
    from enquery.configuration import ConfigError
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.paths import ArtefactsNotFoundError

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (CheckpointError, DatasetError, ConfigError, ArtefactsNotFoundError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc

    return wrapper  # type: ignore[return-value]
