"""The ``enquery`` Typer app and what its commands share: the error boundary, the guard that
leaves nothing behind, option helpers. Command modules register on ``app``."""

from __future__ import annotations

import errno
import functools
import inspect
import os
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import typer
from typer.core import TyperGroup
from typer.exceptions import TyperException

DEBUG_ENV = "ENQUERY_DEBUG"


# What the machine says no to (a full disk, a read-only or forbidden place, a port in use):
# the user's to fix, not a bug in enquery.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                       errno.EADDRINUSE, errno.EFBIG, errno.EMFILE, errno.ENAMETOOLONG}


def _user_message(exc: BaseException) -> str | None:
    """The one-line message of an error the user caused, or None for a bug."""
    from enquery.errors import EnqueryError

    if isinstance(exc, EnqueryError):
        return str(exc)
    if isinstance(exc, OSError) and (exc.filename is not None or exc.errno in _ENVIRONMENT_ERRNOS):
        where = exc.filename if exc.filename is not None else "writing"
        return f"{where}: {_strerror(exc)}"
    if isinstance(exc, MemoryError):
        return "out of memory (a size too large for this machine?)"
    return None


def _strerror(exc: OSError) -> str:
    # pyarrow's OSErrors carry the errno but wrap its text ("Error writing bytes ... [errno 28]")
    return os.strerror(exc.errno) if exc.errno else str(exc.strerror or exc)


def _created_top(path: Path) -> Path | None:
    """The highest folder (or the file) a command would create to make ``path``: None when
    ``path`` exists already."""
    path = Path(path).absolute()
    if path.exists() or path.is_symlink():
        return None
    top = path
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    return top


_OUTPUT_PARAMS = ("out", "json_out", "pool", "labels", "journal", "save_rollouts")
# Companions a command writes beside --out when their own option is not given.
_COMPANIONS = {"pool": "-pool", "labels": "-labels", "journal": ".journal.jsonl"}


def _outputs(bound: dict[str, Any]) -> list[Path]:
    """The paths a command may write: its output options (and their default companions)."""
    outs = [Path(bound[n]) for n in _OUTPUT_PARAMS if isinstance(bound.get(n), Path)]
    out = bound.get("out")
    if isinstance(out, Path):
        outs += [out.with_name(out.name + suffix) for name, suffix in _COMPANIONS.items()
                 if name in bound and bound[name] is None]
    return outs


def _guarded(command: Callable[..., Any]) -> Callable[..., Any]:
    """Run ``command`` so that a refused or failed write leaves nothing behind: the paths it was
    given that did not exist before (its outputs) are removed again when it ends in a user
    error or a file-system error; a write error without a file name is reported naming its
    outputs. An interrupted command (Ctrl-C, a kill) keeps what it finished, for a resume."""
    signature = inspect.signature(command)

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        given = [Path(v) for v in bound.arguments.values() if isinstance(v, Path)]
        outputs = _outputs(bound.arguments)
        new = [(p, top) for p in dict.fromkeys(given + outputs)
               if (top := _created_top(p)) is not None]
        try:
            return command(*args, **kwargs)
        except TyperException:
            _remove(new)
            raise
        except (typer.Exit, typer.Abort, SystemExit, KeyboardInterrupt):
            raise
        except Exception as exc:
            if _user_message(exc) is None:
                raise
            _remove(new)
            if isinstance(exc, OSError) and exc.filename is None and outputs:
                from enquery.errors import EnqueryError

                where = ", ".join(str(p) for p in outputs if p.exists() or
                                  any(p == q for q, _ in new)) or str(outputs[0])
                left = "nothing was left there" if new else "what was there is kept"
                raise EnqueryError(f"{where}: {_strerror(exc)}; {left}") from exc
            raise

    return run


def _remove(created: list[tuple[Path, Path]]) -> None:
    """Remove each output the command created, then the folders made on the way to it while
    they are empty: a folder another process filled meanwhile (a concurrent run beside it in
    ``runs/``) stays."""
    import shutil

    from enquery.datasets.versions import foreign_versions
    from enquery.locks import held_elsewhere, release_orphans

    for path, top in created:
        path = path.absolute()
        if path.is_dir() and foreign_versions(path):
            continue  # a concurrent writer's finished version is inside: keep it all
        if _holds_answers(path):
            continue  # a person's labelling journal with answers in it is never removed
        if held_elsewhere(path):
            continue  # a concurrent command holds this folder or journal: it is theirs now
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            elif path.exists() or path.is_symlink():
                path.unlink()
            release_orphans()  # the lock files of what was just removed
            for folder in path.parents:
                if not folder.is_relative_to(top) or any(folder.iterdir()):
                    break
                folder.rmdir()
        except OSError:
            pass  # it could not be made either


def _holds_answers(path: Path) -> bool:
    """A labelling journal (``*.journal.jsonl``) with more than its header line."""
    if not (path.name.endswith(".journal.jsonl") and path.is_file()):
        return False
    try:
        with path.open("rb") as f:
            return sum(1 for line in f if line.strip()) > 1
    except OSError:
        return True


class GuardedTyper(typer.Typer):
    """A Typer whose commands run inside :func:`_guarded`."""

    def command(  # type: ignore[override]
            self, *args: Any, **kwargs: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Register a command, run inside :func:`_guarded`."""
        register = super().command(*args, **kwargs)

        def decorator(function: Callable[..., Any]) -> Callable[..., Any]:
            register(_guarded(function))
            return function

        return decorator


def _kebab(arg: str) -> str:
    if not arg.startswith("--") or "_" not in arg.partition("=")[0]:
        return arg
    name, eq, value = arg.partition("=")
    return name.replace("_", "-") + eq + value


def _forget_interrupt_inside_eval() -> None:
    """CPython marks a Ctrl-C that lands inside ``eval`` of a string (``namedtuple`` does it
    while torch imports) as unhandled even once caught, and ``python -m`` then ends by killing
    itself with SIGINT (exit -2) instead of our 130. Every string eval clears that mark first
    (pythonrun.c, ``run_eval_code_obj``), so a harmless one here clears it."""
    eval("None")  # a constant, evaluated for its side effect on the flag


class _ErrorBoundary(TyperGroup):
    """Every command runs inside this: a user error (a bad file, argument or artefact) ends in
    one ``error: ...`` line and exit code 2, Ctrl-C in exit code 130, anything else is reported
    as a bug (exit 1). ``enquery --debug`` (or ``ENQUERY_DEBUG=1``) shows the traceback."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        # One spelling in the help (--align.updates-per-epoch); the snake-case form a config
        # file or an older card uses (--align.updates_per_epoch) means the same option.
        return super().parse_args(ctx, [_kebab(a) for a in args])

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except (TyperException, typer.Exit, typer.Abort, SystemExit) as exc:
            if type(exc).__name__ == "NoSuchOption":  # an old spelling: name what it became
                found = renamed_option(getattr(exc, "option_name", ""), getattr(exc, "ctx", None))
                if found:
                    vars(exc)["possibilities"] = found
            raise
        except BrokenPipeError:  # `enquery align --help | head`: the reader has all it wants
            quiet_broken_pipe()
        except KeyboardInterrupt:
            if _debug(ctx):
                raise
            _forget_interrupt_inside_eval()
            typer.echo("interrupted: finished artefacts are kept, nothing half-written is left",
                       err=True)
            raise typer.Exit(130) from None
        except Exception as exc:
            if _debug(ctx):
                raise
            message = _user_message(exc)
            if message is not None:
                typer.echo(f"error: {message}", err=True)
                raise typer.Exit(2) from exc
            typer.echo(f"internal error (a bug in enquery; please report it with the command): "
                       f"{type(exc).__name__}: {exc}\nrerun with `enquery --debug ...` for the "
                       "traceback", err=True)
            raise typer.Exit(1) from exc


def named(value: Any) -> Any:
    """Typer callback of every option or argument that names an input artefact: the one naming
    rule (:func:`enquery.paths.resolve`: a path here, else a shipped name, either with an
    optional ``@vNNNN``), so that ``enquery evaluate pi_raw`` works from any folder."""
    from enquery import paths

    if value is None:
        return None
    if isinstance(value, list | tuple):
        return type(value)(named(v) for v in value)
    resolved = paths.resolve(value)
    return Path(resolved) if isinstance(value, Path) else resolved


def quiet_broken_pipe() -> NoReturn:
    """Exit 0 without a word when stdout's reader has gone (the convention of ``head`` and
    ``less``); stdout points at /dev/null first, so the interpreter's own flush at exit
    cannot raise again."""
    sys.stderr.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os._exit(0)


def _install_quiet_broken_pipe() -> None:
    """Typer prints help through rich, whose consoles end a broken pipe with exit code 1; rich
    documents ``Console.on_broken_pipe`` as the hook to change that."""
    import rich.console

    rich.console.Console.on_broken_pipe = lambda self: quiet_broken_pipe()  # type: ignore[method-assign]


_install_quiet_broken_pipe()


# Options renamed when the commands took their config fields as options, whose new name is
# not the old one under a section (that case is found by its last part: --rounds ->
# --queries.active.rounds, --size -> --streamplot.size).
RENAMED = {"--lambda": "--align.lam", "--shaping": "--raw.progress-shaping", "--raw": "--policy",
           "--kappa": "--gmdr.kappa"}


def renamed_option(name: str, ctx: Any) -> list[str]:
    """What an unknown option ``name`` is called on this command now: the explicit renames,
    else every option whose last dotted part is ``name``'s (``--steps`` -> ``--raw.steps``)."""
    if ctx is None or not name.startswith("--"):
        return []
    options = [o for p in ctx.command.params for o in getattr(p, "opts", ()) if o.startswith("--")]
    if name in RENAMED and RENAMED[name] in options:
        return [RENAMED[name]]
    tail = name[2:].replace("_", "-")
    return [o for o in options if o.rsplit(".", 1)[-1] == tail and o != name]


def _debug(ctx: Any) -> bool:
    root = ctx.find_root()
    return bool((root.obj or {}).get("debug")) or os.environ.get(DEBUG_ENV, "") not in ("", "0")


app = GuardedTyper(cls=_ErrorBoundary, add_completion=False, no_args_is_help=True,
                  help="EnQuery: ensemble queries for preference alignment of navigation policies.")


def _show_version(value: bool) -> None:
    if value:
        from enquery import __version__

        typer.echo(f"enquery {__version__}")
        raise typer.Exit()


@app.callback()
def _root(ctx: typer.Context,
          debug: bool = typer.Option(False, "--debug", help="Show tracebacks of errors."),
          version: bool = typer.Option(False, "--version", is_eager=True, callback=_show_version,
                                       help="Show the version and exit.")) -> None:
    """EnQuery: ensemble queries for preference alignment of navigation policies."""
    ctx.obj = {"debug": debug}


def command_line() -> str:
    """The command as typed, for cards."""
    return "enquery " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def check_json_out(path: Path | None, kind: str, overwrite: bool = False,
                   inputs: tuple[Path | None, ...] = ()) -> None:
    """Refuse a ``--json`` file enquery may not write (``enquery.fileio.check_output_file``),
    before the work."""
    from enquery.fileio import check_output_file

    if path is not None:
        try:
            check_output_file(path, kind, overwrite, tuple(p for p in inputs if p is not None))
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--json") from None


OVERWRITE_HELP = "Replace an existing artefact of the same kind at --out (never anything else)."
OVERWRITE_FILE_HELP = "Replace an existing output of the same kind that enquery wrote there."
