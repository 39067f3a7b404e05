"""Every public name of the Python API modules has a docstring (what ``help()`` and an editor
show a user)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import enquery

ROOT = Path(enquery.__file__).parent
API_MODULES = ["hub.py", "reward/model.py", "queries/dataset.py", "datasets/versions.py",
               "datasets/pool.py", "envs/scene.py", "envs/social_nav.py", "envs/config.py",
               "rollouts/trajectory.py", "evaluate/preference.py", "evaluate/metrics.py",
               "teachers/simulated.py", "align/trainer.py", "jobs/align.py", "jobs/reward.py",
               "jobs/queries.py", "jobs/evaluate.py", "limits.py", "fileio.py", "paths.py"]


def _undocumented(path: Path) -> list[str]:
    missing = []
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef | ast.ClassDef) and not node.name.startswith("_"):
            if not ast.get_docstring(node):
                missing.append(node.name)
            if isinstance(node, ast.ClassDef):
                missing += [f"{node.name}.{m.name}" for m in node.body
                            if isinstance(m, ast.FunctionDef) and not m.name.startswith("_")
                            and not ast.get_docstring(m)]
    return missing


@pytest.mark.parametrize("module", API_MODULES)
def test_public_names_have_docstrings(module: str) -> None:
    assert _undocumented(ROOT / module) == []
