"""Teachers that label query pairs: the paper's oracle, scripted preferences, B-Pref teachers."""

from enquery.teachers.simulated import TEACHERS, BPrefTeacher, Oracle, ScriptedTeacher, make_teacher

__all__ = ["TEACHERS", "BPrefTeacher", "Oracle", "ScriptedTeacher", "make_teacher"]
