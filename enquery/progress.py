"""Progress that crosses process boundaries: worker bars the parent's whole-run bar can follow.

A stage that runs its work in a process pool (the pipeline's align and table stages) shows each
worker's tqdm bar on the terminal, but the parent's bar cannot see them. While a parent holds
:func:`following` open, every :class:`ReportingBar` in it or in a process it starts writes its
count to a small JSON file in a folder named by ``ENQUERY_PROGRESS_DIR`` (inherited by spawned
workers), at most once a second and at its close; :func:`run_tasks` notes how many tasks the
stage submits, and :func:`stage_fraction` turns the files into the stage's fraction done.
Outside :func:`following` a ReportingBar is a plain tqdm bar.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tqdm import tqdm

ENV = "ENQUERY_PROGRESS_DIR"
TASKS_FILE = "tasks.json"
_WRITE_EVERY_S = 1.0


def _write(folder: Path, name: str, record: dict[str, Any]) -> None:
    tmp = folder / f".{name}.tmp"
    try:
        tmp.write_text(json.dumps(record))
        os.replace(tmp, folder / name)  # readers never see half a file
    except OSError:  # the parent has moved on and removed the folder: nothing to tell
        pass


class ReportingBar(tqdm):
    """A tqdm bar that also reports ``n / total`` to the folder of :data:`ENV`, when set (even
    when the bar itself is disabled)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        folder = os.environ.get(ENV)
        self._folder = Path(folder) if folder else None
        self._name = f"{os.getpid()}_{id(self)}.json"
        self._count, self._written = 0.0, 0.0

    def update(self, n: float | None = 1) -> bool | None:
        self._count += 1 if n is None else n
        if self._folder is not None and time.monotonic() - self._written >= _WRITE_EVERY_S:
            self._report()
        return super().update(n)

    def _report(self) -> None:
        assert self._folder is not None
        self._written = time.monotonic()
        _write(self._folder, self._name, {"n": self._count, "total": self.total or 0})

    def close(self) -> None:
        if getattr(self, "_folder", None) is not None and self.total:
            self._count = max(self._count, float(self.total))  # a finished task is done
            self._report()
        super().close()


def expect_tasks(count: int) -> None:
    """Note that the current stage submits ``count`` tasks (its fraction's denominator)."""
    folder = os.environ.get(ENV)
    if folder:
        _write(Path(folder), TASKS_FILE, {"tasks": count})


def stage_fraction(folder: Path) -> float | None:
    """The fraction done of the stage reporting into ``folder``: the mean over its expected
    tasks of each bar's n / total (a task not started yet counts 0); None before any report."""
    try:
        names = [p for p in folder.glob("*.json") if p.name != TASKS_FILE]
        tasks = json.loads((folder / TASKS_FILE).read_text())["tasks"] if (
            folder / TASKS_FILE).is_file() else 0
        records = [json.loads(p.read_text()) for p in names]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    fractions = [min(1.0, r["n"] / r["total"]) for r in records if r.get("total")]
    if not fractions:
        return None
    return min(1.0, sum(fractions) / max(int(tasks), len(fractions)))


@contextmanager
def following() -> Iterator[Path]:
    """A fresh folder the bars of this process and the processes it starts report into while
    the block runs; removed afterwards."""
    previous = os.environ.get(ENV)
    folder = Path(tempfile.mkdtemp(prefix="enquery-progress-"))
    os.environ[ENV] = str(folder)
    try:
        yield folder
    finally:
        if previous is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = previous
        shutil.rmtree(folder, ignore_errors=True)
