"""A teacher of the user's own, named ``FILE.py:NAME`` or ``package.module:NAME`` wherever a
teacher's name is asked for (``--labels.teacher``, the panel's ``--teachers`` and ``--judges``).

``NAME`` is either a teacher, ``(a, b, rng) -> 1 | 0 | 0.5 | None`` on two
:class:`~enquery.rollouts.trajectory.Trajectory` segments, or a utility
``(trajectory) -> float`` wrapped in :func:`utility_teacher` (the higher utility is preferred).
Only code the user names is imported, never code from a dataset or checkpoint. Worker
processes import it by the same name, so a file path must be one they can read.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enquery.configs.teachers import is_custom
from enquery.errors import InvalidInputError
from enquery.rollouts.trajectory import Trajectory

Preference = float | None
Teacher = Callable[[Trajectory, Trajectory, np.random.Generator], Preference]


@dataclass(frozen=True)
class UtilityTeacher:
    """Prefers the segment of higher ``utility`` (equal within ``equal_margin``)."""

    utility: Callable[[Trajectory], float]
    equal_margin: float = 1e-6

    def __call__(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> Preference:
        ua, ub = float(self.utility(a)), float(self.utility(b))
        if abs(ua - ub) <= self.equal_margin:
            return 0.5
        return 1.0 if ua > ub else 0.0


def utility_teacher(utility: Callable[[Trajectory], float],
                    equal_margin: float = 1e-6) -> UtilityTeacher:
    """A teacher preferring the higher ``utility``: write a preference as one function."""
    return UtilityTeacher(utility, equal_margin)


def _module(spec: str, name: str) -> Any:
    if spec.endswith(".py"):
        path = Path(spec).expanduser().resolve()
        if not path.is_file():
            raise InvalidInputError(f"teacher {name!r}: no file {path}")
        key = "enquery_teacher_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
        if key in sys.modules:
            return sys.modules[key]
        found = importlib.util.spec_from_file_location(key, path)
        if found is None or found.loader is None:
            raise InvalidInputError(f"teacher {name!r}: {path} cannot be imported")
        module = importlib.util.module_from_spec(found)
        sys.modules[key] = module
        try:
            found.loader.exec_module(module)
        except Exception as err:
            del sys.modules[key]
            raise InvalidInputError(f"teacher {name!r}: importing {path} failed: {err!r}") from err
        return module
    try:
        return importlib.import_module(spec)
    except ImportError as err:
        raise InvalidInputError(f"teacher {name!r}: cannot import module {spec!r}: {err}") from err


def source_digest(name: str) -> str | None:
    """The SHA-256 of the file that defines the user's teacher ``name`` (None when it has no
    readable source file): label datasets record it, since their teacher is known by name."""
    if not is_custom(name):
        return None
    spec = name.rpartition(":")[0]
    if spec.endswith(".py"):
        path: Path | None = Path(spec).expanduser().resolve()
    else:
        try:
            found = importlib.util.find_spec(spec)
        except (ImportError, ValueError):
            return None
        path = Path(found.origin) if found is not None and found.origin else None
    if path is None or not path.is_file():
        return None
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_custom_teacher(name: str) -> Teacher:
    """The teacher ``name`` names; a missing file, module or attribute, or one that is not
    callable, is refused naming it."""
    spec, _, attribute = name.rpartition(":")
    if not spec or not attribute.isidentifier():
        raise InvalidInputError(f"teacher {name!r}: expected FILE.py:NAME or module:NAME")
    module = _module(spec, name)
    teacher = getattr(module, attribute, None)
    if teacher is None:
        raise InvalidInputError(f"teacher {name!r}: {spec} defines no {attribute!r}")
    if not callable(teacher):
        raise InvalidInputError(f"teacher {name!r}: {attribute!r} is not callable (a teacher "
                                "(a, b, rng) -> preference, or utility_teacher(fn))")
    return teacher
