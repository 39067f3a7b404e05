"""A teacher of the user's own, named FILE.py:NAME or module:NAME, wherever a teacher is named."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from enquery.cli import app
from enquery.envs import Scene
from enquery.errors import InvalidInputError
from enquery.queries.dataset import read_labels
from enquery.rollouts import rollout
from enquery.teachers.simulated import make_teacher

PREFS = '''
from enquery.teachers.custom import utility_teacher

# Prefers ending up farther to the left (+y): a preference no built-in teacher holds.
keep_left = utility_teacher(lambda t: float(t.poses[-1, 1]))


def always_a(a, b, rng):
    return 1.0

not_a_teacher = 3
'''


@pytest.fixture
def prefs(tmp_path: Path) -> Path:
    path = tmp_path / "my_prefs.py"
    path.write_text(PREFS)
    return path


def test_a_users_file_names_a_teacher_and_bad_names_are_refused(prefs: Path, rng) -> None:
    steady = lambda o: np.tile([1.0, 0.0], (len(o), 1))  # noqa: E731
    up, = rollout(steady, [Scene((0.0, 0.0, 1.5), (3.0, 0.0), (5.0, 5.0))], max_steps=5)
    down, = rollout(steady, [Scene((0.0, 0.0, -1.5), (3.0, 0.0), (5.0, 5.0))], max_steps=5)
    keep_left = make_teacher(f"{prefs}:keep_left")
    assert keep_left(up, down, rng) == 1.0 and keep_left(down, up, rng) == 0.0
    assert keep_left(up, up, rng) == 0.5
    assert make_teacher(f"{prefs}:always_a")(down, up, rng) == 1.0
    assert make_teacher("enquery.teachers.simulated:Oracle")()(up, down, rng) in (0.0, 1.0, 0.5)
    for name, message in [(f"{prefs}:nobody", "defines no 'nobody'"),
                          (f"{prefs}:not_a_teacher", "is not callable"),
                          (f"{prefs.parent}/missing.py:keep_left", "no file"),
                          ("no_such_module_xyz:f", "cannot import module 'no_such_module_xyz'"),
                          (f"{prefs}:", "expected FILE.py:NAME")]:
        with pytest.raises(InvalidInputError, match=message):
            make_teacher(name)
    broken = prefs.parent / "broken.py"
    broken.write_text("raise RuntimeError('oops')\n")
    with pytest.raises(InvalidInputError, match=r"importing .*broken.py failed"):
        make_teacher(f"{broken}:f")


def test_the_label_command_labels_with_a_users_teacher(prefs: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels"
    result = CliRunner().invoke(app, ["label", "--queries", "datasets/enq_queries",
                                      "--labels.teacher", f"{prefs}:always_a", "--out", str(out)])
    assert result.exit_code == 0, result.output
    labels = read_labels(out)
    assert len(labels.preferences) > 0 and set(labels.preferences.values()) == {1.0}
    # The teacher is known by name; the record says which file content it was.
    manifest = json.loads(next(out.rglob("manifest.json")).read_text())
    assert hashlib.sha256(prefs.read_bytes()).hexdigest() in json.dumps(manifest)


def test_the_panel_takes_a_users_teachers_and_refuses_a_bad_one(prefs: Path) -> None:
    from enquery.experiments.panel_config import PanelConfig

    cfg = PanelConfig(teachers=(f"{prefs}:keep_left",), judges=("oracle", f"{prefs}:keep_left"))
    assert cfg.labelled() == ("random", f"{prefs}:keep_left")
    with pytest.raises(InvalidInputError, match="defines no 'nobody'"):
        PanelConfig(teachers=("oracle",), judges=(f"{prefs}:nobody",))
    with pytest.raises(InvalidInputError, match="unknown teacher 'nobody'"):
        PanelConfig(teachers=("nobody",))
