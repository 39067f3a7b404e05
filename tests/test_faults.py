"""SIGKILL a writing command at several points of its run: what was there stays readable, and
the target is either the old artefact or the complete new one, never a half-written one."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from enquery.datasets.pool import write_pool
from enquery.datasets.versions import dataset_problems, version_names
from enquery.envs import evaluation_scenes
from enquery.queries.dataset import read_labels, read_queries, write_labels, write_queries
from enquery.queries.segments import segment_queries
from enquery.reward.model import RewardModel
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

pytestmark = pytest.mark.slow
KILL_POINTS = 4


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("faults")
    pool = rollout(GoToGoalController(), evaluation_scenes(7, 3), max_steps=50)
    write_queries(root / "q", write_pool(root / "pool", pool),
                  segment_queries(pool, 8, 20, np.random.default_rng(0)), method="bl")
    write_labels(root / "labels", read_queries(root / "q"), {i: float(i % 2) for i in range(8)},
                 teacher="oracle")
    return root


def _enquery(*args: str) -> list[str]:
    return [sys.executable, "-m", "enquery.cli", *args]


def _kill_at_points(command: list[str], check) -> int:
    """Run ``command`` once to time it, then kill it at KILL_POINTS points spread over that
    time; ``check()`` after each. Returns how many kills landed before the command ended."""
    t0 = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    duration = time.perf_counter() - t0
    check()
    landed = 0
    for k in range(KILL_POINTS):
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(duration * (k + 0.5) / KILL_POINTS)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            landed += 1
        proc.wait()
        check()
    return landed


def test_killed_train_reward_keeps_a_loadable_model(data, tmp_path):
    out = tmp_path / "rm"
    command = _enquery("train-reward", "--preferences", str(data / "labels"), "--out", str(out),
                       "--reward.steps", "200", "--overwrite")

    def check() -> None:
        model = RewardModel.load(out)  # the old model or the new one, complete
        assert np.isfinite(model.rewards(np.zeros((2, model.obs_dim)), np.zeros((2, 2)))).all()

    assert _kill_at_points(command, check) >= KILL_POINTS // 2


def test_killed_label_keeps_every_version(data, tmp_path):
    out = tmp_path / "labels"
    command = _enquery("label", "--queries", str(data / "q"), "--out", str(out))

    def check() -> None:
        assert dataset_problems(out) == []
        for name in version_names(out):
            assert len(read_labels(out, name).preferences) == 8

    assert _kill_at_points(command, check) >= KILL_POINTS // 2
    assert dataset_problems(data / "labels") == []  # the inputs were only read


@pytest.fixture(scope="module")
def startup_s() -> float:
    """How long the interpreter takes to reach enquery's code on this machine now: the
    ``--version`` fast path returns from there, just before the Ctrl-C handler is installed."""
    t0 = time.perf_counter()
    subprocess.run(_enquery("--version"), check=True, capture_output=True)
    return time.perf_counter() - t0


@pytest.mark.parametrize("delay", [0.1, 0.6, 2.0])
def test_ctrl_c_at_start_is_one_line_and_exit_130(delay, startup_s):
    """SIGINT while the command is still importing torch and pybullet (the first seconds):
    one line, exit code 130, no traceback. An interrupt before the interpreter reaches
    enquery's code (~40 ms quiet, longer on a loaded machine) is Python's own, so the earliest
    point is taken after that."""
    from enquery import paths

    delay = max(delay, 1.5 * startup_s)

    # As from a terminal: Ctrl-C at its default (pytest-xdist workers ignore SIGINT, and a
    # child inherits that; enquery then keeps it ignored, as under nohup).
    proc = subprocess.Popen(_enquery("evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "200"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err.strip().splitlines()[-1]


def test_ctrl_c_inside_a_string_eval_still_exits_130(tmp_path):
    """A Ctrl-C that lands inside ``eval`` of a string (``namedtuple`` while torch imports) is
    left marked unhandled by CPython, and ``python -m`` then killed itself with SIGINT (exit -2)
    after our one line; the boundary clears the mark. Deterministic: the signal is raised there."""
    (tmp_path / "ctrl_c_in_eval.py").write_text(
        "import signal\n"
        "from enquery.cli.common import _ErrorBoundary\n"
        "import typer\n"
        "app = typer.Typer(cls=_ErrorBoundary)\n"
        "@app.command()\n"
        "def run() -> None:\n"
        "    eval('__import__(\"signal\").raise_signal(__import__(\"signal\").SIGINT)')\n"
        "@app.command()\n"
        "def other() -> None:\n"
        "    pass\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "app()\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    done = subprocess.run([sys.executable, "-m", "ctrl_c_in_eval", "run"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("interrupted")


@pytest.mark.parametrize("where", ["import", "work"])
def test_ctrl_c_inside_an_import_ends_at_once_with_130(tmp_path, where):
    """A library that swallows a Ctrl-C during its import leaves a module half made (CI saw
    numpy without ``logical_or``, reported later as an internal error): inside an import the
    command's handler ends the process at once with 130; elsewhere it stays a KeyboardInterrupt,
    so the command's clean-up runs. Deterministic: the signal is raised there."""
    (tmp_path / "swallows.py").write_text(
        "import signal\n"
        "try:\n"
        "    signal.raise_signal(signal.SIGINT)\n"
        "except BaseException:\n"
        "    pass\n")
    trigger = ("import swallows" if where == "import"
               else "signal.raise_signal(signal.SIGINT)")
    (tmp_path / "run_it.py").write_text(
        "import signal, sys\n"
        "from enquery.cli import interrupt_outside_imports\n"
        "signal.signal(signal.SIGINT, interrupt_outside_imports)\n"
        "try:\n"
        f"    {trigger}\n"
        "except KeyboardInterrupt:\n"
        "    sys.exit(3)\n"
        "print('continued')\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    done = subprocess.run([sys.executable, str(tmp_path / "run_it.py")], env=env,
                          capture_output=True, text=True, timeout=120)
    if where == "import":
        assert done.returncode == 130 and "continued" not in done.stdout, done
        assert done.stderr.strip().splitlines()[-1].startswith("interrupted")
    else:
        assert done.returncode == 3, done


def test_writers_started_together_get_a_version_each(data, tmp_path):
    """Eight ``label`` runs into one new dataset at the same instant: every one succeeds with
    its own version, LATEST names the newest, and the dataset verifies."""
    out = tmp_path / "labels"
    procs = [subprocess.Popen(_enquery("label", "--queries", str(data / "q"), "--out", str(out),
                                       "--labels.teacher", "random", "--labels.seed", str(i)),
                              stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(8)]
    results = [(p.wait(timeout=300), p.stdout.read() if p.stdout else "") for p in procs]
    assert all(rc == 0 for rc, _ in results), results
    names = version_names(out)  # eight writers; one whose labels equal the newest adds none
    assert names == [f"v{i:04d}" for i in range(1, len(names) + 1)] and len(names) >= 6
    reported = {line.split("@")[1].split()[0] for _, text in results for line in text.splitlines()
                if line.startswith("labels ")}
    assert reported == set(names)  # every writer got a version, none was lost
    contents = [tuple(sorted(read_labels(out, n).preferences.items())) for n in names]
    assert all(a != b for a, b in itertools.pairwise(contents))  # a repeat of the newest adds none
    assert (out / "LATEST").read_text().strip() == names[-1] and dataset_problems(out) == []
