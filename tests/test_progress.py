"""Worker bars the parent can follow (enquery.progress), through a real spawn pool."""

import threading
import time
from pathlib import Path

import pytest

from enquery.progress import ReportingBar, following, stage_fraction
from enquery.runs.tasks import run_tasks


def _half_then_wait(go: str) -> int:
    """Half of a 10-step bar, then the other half once ``go`` exists."""
    bar = ReportingBar(total=10, disable=True)
    bar.update(5)  # a bar's first update reports at once
    while not Path(go).exists():
        time.sleep(0.05)
    bar.update(5)
    bar.close()
    return 1


def _wait_for(folder: Path, value: float, timeout: float = 60.0) -> float | None:
    t0, seen = time.monotonic(), None
    while time.monotonic() - t0 < timeout:
        seen = stage_fraction(folder)
        if seen is not None and abs(seen - value) < 1e-9:
            return seen
        time.sleep(0.05)
    return seen


@pytest.mark.slow
def test_the_parent_sees_its_pool_workers_progress_and_counts_tasks_not_started(tmp_path):
    go = tmp_path / "go"
    with following() as folder:
        assert stage_fraction(folder) is None  # nothing reported yet
        done: list[int] = []
        runner = threading.Thread(target=lambda: done.extend(
            r for _, r in run_tasks(_half_then_wait, {k: (str(go),) for k in range(3)},
                                    workers=2)))
        runner.start()
        # two of three tasks run, each half done: 1/3 of the stage (the third counts 0)
        assert _wait_for(folder, (0.5 + 0.5) / 3) == pytest.approx(1 / 3)
        go.touch()
        runner.join(timeout=120)
        assert done == [1, 1, 1] and stage_fraction(folder) == 1.0
    assert not folder.exists()  # the folder goes with the block

