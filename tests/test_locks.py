"""One writer per run folder and per labelling journal: a second enquery command started on
the same one is refused at once, naming the holder's PID, and nothing of the first is lost."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from enquery.checkpoints.folder import claim_run_folder
from enquery.errors import InvalidInputError

HOLD = ("import sys, time; from pathlib import Path; from enquery.locks import {fn}; "
        "{fn}(Path(sys.argv[1])); print('held', flush=True); time.sleep(600)")


def _holder(fn: str, path: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", HOLD.format(fn=fn), str(path)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_of_a_run_folder_is_refused_naming_the_holder(tmp_path):
    run = tmp_path / "run"
    holder = _holder("hold_folder", run)
    try:
        refusal = rf"in use by another enquery command \(PID {holder.pid}\)"
        with pytest.raises(InvalidInputError, match=refusal):
            claim_run_folder(run, "pipeline-run")
        assert not (run / "enquery-run.json").exists()  # nothing written by the refused one
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    claim_run_folder(run, "pipeline-run")  # the kernel released the killed holder's lock
    claim_run_folder(run, "pipeline-run")  # and the lock is re-entrant within a process


def test_a_second_labelling_session_on_a_journal_is_refused(tmp_path):
    from enquery.teachers.human import Journal

    journal = tmp_path / "answers.jsonl"
    holder = _holder("hold_journal", journal)
    try:
        with pytest.raises(InvalidInputError, match=f"PID {holder.pid}"):
            Journal(journal, "q@v0001", "0" * 64)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    Journal(journal, "q@v0001", "0" * 64).record(0, "A")
    assert Journal(journal, "q@v0001", "0" * 64).answers == {0: "A"}


def _label_command(queries: Path, out: Path) -> list[str]:
    code = ("import sys; from enquery.cli import main; sys.argv = ['enquery', 'label', "
            f"'--queries', {str(queries)!r}, '--labels.teacher', 'human', '--port', '0', "
            f"'--out', {str(out)!r}]; main()")
    return [sys.executable, "-c", code]


@pytest.mark.slow
def test_two_label_servers_on_one_journal_one_serves_one_refuses(tmp_path):
    from enquery.datasets.pool import write_pool
    from enquery.envs import evaluation_scenes
    from enquery.queries.dataset import write_queries
    from enquery.queries.segments import segment_queries
    from enquery.rollouts import rollout
    from enquery.rollouts.scripted import GoToGoalController

    pool = rollout(GoToGoalController(), evaluation_scenes(4, 2), max_steps=40)
    write_queries(tmp_path / "q", write_pool(tmp_path / "pool", pool),
                  segment_queries(pool, 4, 10, np.random.default_rng(0)), method="bl")
    out = tmp_path / "labels"
    env = {**os.environ, "ENQUERY_NO_BROWSER": "1"}
    first = subprocess.Popen(_label_command(tmp_path / "q", out), stderr=subprocess.PIPE,
                             stdout=subprocess.DEVNULL, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        journal = out.with_name(out.name + ".journal.jsonl")
        while not journal.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert journal.exists(), "the first server never opened its journal"
        before = journal.read_bytes()
        second = subprocess.run(_label_command(tmp_path / "q", out), capture_output=True,
                                text=True, env=env, timeout=120)
        assert second.returncode == 2, second.stderr
        assert f"PID {first.pid}" in second.stderr and second.stderr.count("\n") == 1
        assert first.poll() is None and journal.read_bytes() == before  # the first serves on
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=60)


@pytest.mark.slow
def test_two_pipelines_into_one_new_folder_one_runs_one_refuses(tmp_path):
    out = tmp_path / "run"
    code = ("import sys; from enquery.cli import main; sys.argv = ['enquery', 'pipeline', "
            f"'--preset', 'tiny', '--out', {str(out)!r}]; main()")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=900), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    refused = next(err for rc, err in results if rc == 2)
    assert "in use by another enquery command (PID" in refused
    assert (out / "report.md").is_file() and (out / "evaluation.json").is_file()
