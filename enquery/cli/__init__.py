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

COMMAND_MODULES = ("align", "core", "explain", "pipeline", "reward", "study", "train")


def _interrupted_while_starting(signum: int, frame: Any) -> None:
    sys.stderr.write("\ninterrupted before the command started; nothing was written\n")
    sys.stderr.flush()
    os._exit(130)


def interrupt_outside_imports(signum: int, frame: Any) -> None:
    """Ctrl-C once a command runs: a KeyboardInterrupt (the command's clean-up runs, then the
    error boundary's one line and exit 130), except while a module is being imported (a command
    imports torch and pybullet when it starts). A library may swallow the interrupt there and
    leave a module half made (numpy without ``logical_or``: a baffling error later), so there
    the process ends at once with 130, as a kill would; every writer is kill-safe
    (tests/test_faults.py kills them at many points)."""
    f = frame
    while f is not None:
        if f.f_code.co_filename.startswith("<frozen importlib"):
            sys.stdout.flush()
            sys.stderr.write("\ninterrupted: finished artefacts are kept, nothing half-written "
                             "is left\n")
            sys.stderr.flush()
            os._exit(130)
        f = f.f_back
    raise KeyboardInterrupt


def load_app(modules: tuple[str, ...] = COMMAND_MODULES) -> Any:
    """The Typer app with the command ``modules`` (default: all) registered on it."""
    import importlib

    from enquery.cli.common import app

    for name in modules:
        importlib.import_module(f"enquery.cli.{name}")
    return app


# The top-level listing, so that ``enquery``, ``enquery --help`` and ``enquery --version``
# answer without importing torch (tests/test_cli.py checks it against the real commands).
SUMMARY = "EnQuery: ensemble queries for preference alignment of navigation policies."
COMMANDS: tuple[tuple[str, str], ...] = (
    ("align", "Relabel the buffer with r* = lambda R_hat + (1 - lambda) r and align by batch..."),
    ("alignment-table", "Paper Table II: each method at each N_Q aligned `repeats` times, and "
     "RAW..."),
    ("preference-panel", "EnQ and BL aligned to every teacher of a panel and to random labels "
     "(the..."),
    ("demo", "Roll out pi_raw (or --policy) on seeded scenes and write a trajectory plot."),
    ("label", "Label every query of a dataset with a simulated teacher, or a person in the..."),
    ("artefacts", "Copy the shipped cards and datasets beside an installed package (then "
     "set..."),
    ("streamplot", "Paper figure c1: settled driving directions over a traversal heat map, "
     "per..."),
    ("record", "Write a rerun recording of rollouts, query pairs or a stream plot (view:..."),
    ("pipeline", "The main job: queries, labels, reward models, alignment, evaluation, report."),
    ("train-reward", "Train the Bradley-Terry reward model R_hat(s, a) on a preference "
     "dataset."),
    ("score", "Per-step rewards and per-episode returns of a trajectory pool under a "
     "reward..."),
    ("query-efficiency", "Paper figure b2: reward-model accuracy vs N_Q for EnQ and BL, native "
     "and..."),
    ("active-queries", "Active vs uniform queries (EnQ and BL): accuracy vs N_Q, optional "
     "aligned..."),
    ("reward-inputs", "Which reward inputs learn a preference they were not told about, from "
     "N_Q..."),
    ("train-raw", "Train the raw TD3 policy pi_raw (resumable, with a learning curve and a "
     "model..."),
    ("train-ensemble", "Train an EnQuery ensemble with GMDR from pi_raw's weights and replay "
     "buffer."),
    ("ensemble-grid", "Paper figure a1: diversity and success rate over kappa x T (parallel "
     "over..."),
    ("evaluate", "Evaluate a deterministic policy (or every member of an ensemble, with its..."),
    ("datasets", "Inspect versioned datasets."),
    ("query", "Generate query datasets."),
    ("study", "A preference study with several people: serve, report, align."),
)


# Which module defines each command, so that ``enquery COMMAND ...`` imports that module alone
# (tests/test_cli.py checks it against the app).
MODULE_OF = {
    "align": "align", "alignment-table": "align", "preference-panel": "align", "demo": "core",
    "label": "core", "artefacts": "core", "datasets": "core", "query": "core",
    "streamplot": "explain", "record": "explain", "pipeline": "pipeline", "train-reward": "reward",
    "score": "reward", "query-efficiency": "reward", "active-queries": "reward",
    "reward-inputs": "reward", "train-raw": "train", "train-ensemble": "train",
    "ensemble-grid": "train", "evaluate": "train", "study": "study",
}


def _modules_for(args: list[str]) -> tuple[str, ...]:
    """The command modules ``args`` need: the named command's alone, else all (a misspelt
    command gets Typer's "No such command" with the full listing)."""
    words = [a for a in args if a != "--debug"]
    module = MODULE_OF.get(words[0]) if words else None
    return (module,) if module else COMMAND_MODULES


def top_level_help() -> str:
    """The text of ``enquery --help`` (from the static listing)."""
    width = max(len(name) for name, _ in COMMANDS) + 2
    lines = ["Usage: enquery [OPTIONS] COMMAND [ARGS]...", "", f"  {SUMMARY}", "",
             "Options:", "  --debug    Show tracebacks of errors.",
             "  --version  Show the version and exit.", "  --help     Show this message and exit.",
             "", "Commands:"]
    lines += [f"  {name:<{width}}{text}" for name, text in COMMANDS]
    lines += ["", "enquery COMMAND --help shows a command's options."]
    return "\n".join(lines)


def _fast_path(args: list[str]) -> bool:
    """Answer the top-level help and the version without loading any command."""
    if args in ([], ["--help"], ["-h"]):
        print(top_level_help())
        return True
    if args == ["--version"]:
        from enquery import __version__

        print(f"enquery {__version__}")
        return True
    return False


def _load_or_exit(modules: tuple[str, ...]) -> Any:
    """The app; a user error met while building it (the commands' options are made from default
    configs, which check ``ENQUERY_LIMIT_*`` and ``ENQUERY_NO_LIMITS``) is one line, exit 2."""
    from enquery.errors import EnqueryError

    try:
        return load_app(modules)
    except EnqueryError as exc:
        sys.stderr.write(f"error: {exc}\n")
        sys.exit(2)


def main() -> None:
    """The ``enquery`` entry point: the fast answers, else the Ctrl-C handler, the commands and the
    app."""
    try:
        if _fast_path(sys.argv[1:]):
            return
    except BrokenPipeError:  # `enquery --help | head`
        os._exit(0)
    modules = _modules_for(sys.argv[1:])
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started with Ctrl-C ignored (nohup &)
        app = _load_or_exit(modules)
    else:
        previous = signal.signal(signal.SIGINT, _interrupted_while_starting)
        try:
            app = _load_or_exit(modules)
        finally:
            # From here Ctrl-C is a KeyboardInterrupt again (outside imports): the error
            # boundary turns it into one line and exit code 130 after the command's own
            # clean-up ran.
            signal.signal(signal.SIGINT, interrupt_outside_imports
                          if previous in (signal.default_int_handler, signal.SIG_DFL)
                          or not callable(previous) else previous)
    try:
        app()
    except BrokenPipeError:  # raised outside a command (Typer's own help and usage output)
        from enquery.cli.common import quiet_broken_pipe

        quiet_broken_pipe()


def __getattr__(name: str) -> Any:
    if name == "app":
        return load_app()
    if name in COMMAND_MODULES:
        import importlib

        return importlib.import_module(f"enquery.cli.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["COMMANDS", "COMMAND_MODULES", "MODULE_OF", "load_app", "main", "top_level_help"]
