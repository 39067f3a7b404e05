"""Teachers that label query pairs: the paper's oracle, scripted preferences, B-Pref teachers,
and a user's own (``FILE.py:NAME``, :func:`utility_teacher`)."""

from enquery.teachers.custom import UtilityTeacher, utility_teacher
from enquery.teachers.simulated import (
    HELD_OUT_TEACHERS,
    TEACHERS,
    BPrefTeacher,
    Oracle,
    ScriptedTeacher,
    make_teacher,
)

__all__ = ["HELD_OUT_TEACHERS", "TEACHERS", "BPrefTeacher", "Oracle", "ScriptedTeacher",
           "UtilityTeacher", "make_teacher", "utility_teacher"]
