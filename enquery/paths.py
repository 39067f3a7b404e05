"""Where the shipped artefacts live (the main job's embedded defaults).

The home is ``$ENQUERY_HOME`` when set (any folder holding ``cards/`` and ``datasets/``: a
checkout, or a copy of them beside an installed wheel), else the source checkout this package
runs from. Names resolve on access (``paths.RAW_POLICY``), so setting ``ENQUERY_HOME`` after
import works too.
"""

from __future__ import annotations

import os
from pathlib import Path

from enquery.errors import EnqueryError

_CHECKOUT = Path(__file__).resolve().parents[1]


class ArtefactsNotFoundError(FileNotFoundError, EnqueryError):
    """Neither ``$ENQUERY_HOME`` nor a source checkout holds the shipped artefacts."""


def home() -> Path:
    """The folder holding the shipped ``cards/`` and ``datasets/``: ``$ENQUERY_HOME``, else the
    source checkout."""
    env = os.environ.get("ENQUERY_HOME")
    if env:
        root = Path(env).expanduser()
        if not ((root / "cards").is_dir() and (root / "datasets").is_dir()):
            raise ArtefactsNotFoundError(f"ENQUERY_HOME={env}: expected a folder holding cards/ and "
                                    "datasets/ (the shipped artefacts of the enquery repository)")
        return root.resolve()
    if (_CHECKOUT / "cards").is_dir() and (_CHECKOUT / "datasets").is_dir():
        return _CHECKOUT
    raise ArtefactsNotFoundError(
        "the shipped artefacts (cards/, datasets/) were not found beside the installed package; "
        "copy them with `enquery artefacts --from CHECKOUT_OR_SDIST --to DIR` and set "
        "ENQUERY_HOME=DIR (or pass the inputs as paths)")


_NAMES = {
    "REPO_ROOT": (),
    "CARDS": ("cards",),
    "DATASETS": ("datasets",),
    "RAW_POLICY": ("cards", "pi_raw"),
    "RAW_BUFFER_DATASET": ("datasets", "pi_raw_replay_buffer"),
    # The buffer's parquet file itself, for readers such as ``datasets.Dataset.from_parquet``;
    # enquery reads the dataset (RAW_BUFFER_DATASET), whose manifest checks the file.
    "RAW_REPLAY_BUFFER": ("datasets", "pi_raw_replay_buffer", "versions", "v0001",
                          "replay_buffer.parquet"),
    "ENSEMBLE": ("cards", "enquery_ensemble"),
}


def resolve(spec: str | Path) -> str:
    """The one naming rule for every input that names an artefact (a policy, an ensemble, a
    reward model or a dataset), on the command line and in the Python API: ``SPEC`` or
    ``SPEC@vNNNN``, where SPEC is a path that exists here, else a shipped name (one path part)
    looked up in the enquery home's ``cards/``, then its ``datasets/``. The pin is kept; what
    matches nothing comes back unchanged, for its reader to report as missing."""
    text = str(spec)
    base, at, version = text.partition("@")
    local = Path(base)
    if (local.exists() or local.is_symlink() or len(local.parts) != 1
            or base in ("", ".", "..")):
        return text
    try:
        root = home()
    except ArtefactsNotFoundError:
        return text
    for folder in ("cards", "datasets"):
        shipped = root / folder / base
        if shipped.is_dir():
            return f"{shipped}{at}{version}"
    return text


def resolve_path(spec: str | Path) -> Path:
    """:func:`resolve` for inputs that take no ``@vNNNN`` pin (checkpoint folders)."""
    return Path(resolve(spec))


def __getattr__(name: str) -> Path:
    if name in _NAMES:
        return home().joinpath(*_NAMES[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def shown(path: Path) -> str:
    """A path as cards and run records show it: relative to the home when inside it (so
    records do not name this machine's folders), else as given."""
    try:
        return Path(path).resolve().relative_to(home()).as_posix()
    except (ValueError, ArtefactsNotFoundError):
        return str(path)
