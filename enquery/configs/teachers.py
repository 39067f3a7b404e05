"""The simulated teachers' names (the teachers: :mod:`enquery.teachers.simulated`), so that a
config can refuse an unknown one without loading the simulator."""

from __future__ import annotations

from pathlib import Path

from enquery.errors import InvalidInputError

# Never used to choose a setting (see their statistics): the recipe's check on preferences
# outside the panel.
HELD_OUT_TEACHERS = ("sooner-arrival", "gentle-speed", "not-towards-human", "polite-and-efficient")

# The preference panel's teachers: eight scripted preferences and the oracle's preference under
# B-Pref's six noise models (the panel experiment, and the teachers a study's participants are
# compared with).
PANEL = ("oracle", "shorter-path", "smoother-path", "pass-left", "pass-right", "personal-space",
         "obstacle-clearance", "slow-near-human", "bpref-oracle", "bpref-stoc", "bpref-mistake",
         "bpref-myopic", "bpref-skip", "bpref-equal")

# Every built-in teacher (enquery.teachers.simulated.TEACHERS has one maker for each).
TEACHER_NAMES = (*PANEL[:8], *HELD_OUT_TEACHERS, "random", *PANEL[8:])


def is_custom(name: str) -> bool:
    """Whether ``name`` names a user's teacher (``FILE.py:NAME`` or ``module:NAME``)."""
    return ":" in name


def check_teacher_name(name: str) -> None:
    """Refuse a name that is no built-in teacher and no user's teacher spec, or a user's
    ``FILE.py:NAME`` whose file is missing. (A user's teacher is only loaded, running its code,
    by :func:`enquery.teachers.simulated.make_teacher`.)"""
    if not is_custom(name):
        if name not in TEACHER_NAMES:
            raise InvalidInputError(f"unknown teacher {name!r}; known: {sorted(TEACHER_NAMES)}, "
                                    "'human', or one of your own as FILE.py:NAME or module:NAME")
        return
    spec, _, attribute = name.rpartition(":")
    if not spec or not attribute.isidentifier():
        raise InvalidInputError(f"teacher {name!r}: expected FILE.py:NAME or module:NAME")
    if spec.endswith(".py") and not Path(spec).expanduser().resolve().is_file():
        raise InvalidInputError(f"teacher {name!r}: no file {Path(spec).expanduser().resolve()}")
