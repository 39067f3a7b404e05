"""Content-keyed experiment cells: plan each cell, run the missing ones over a process pool
or Ray, read back every finished one.

A cell is a resumable stage (:mod:`enquery.runs.stages`) whose key covers its settings and the
content of the files it reads, so a killed experiment restarted with the same inputs runs only
what is missing, and a changed input reruns exactly the cells it touches. Every experiment
plans its cells through this one class, so every one resumes, runs on Ray (``--ray``) and
records its resolved config (``config.json``) the same way. A changed config is not refused:
its cells have other keys, so it runs the cells it needs and keeps the others for a later
return; the summaries read only the cells of the config at hand.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from enquery.checkpoints.folder import CONFIG_FILE, claim_run_folder
from enquery.configuration import to_json
from enquery.fileio import atomic_write
from enquery.runs.stages import Stage, StageRunner


class CellPlan:
    """An experiment's cells in the run folder ``out`` (of ``kind``), whose resolved
    ``config`` (a config dataclass) is recorded as ``out/config.json``."""

    def __init__(self, out: Path, kind: str, config: Any = None) -> None:
        self.out = claim_run_folder(Path(out), kind)
        if config is not None:
            atomic_write(self.out / CONFIG_FILE, to_json(config))
        self.runner = StageRunner(self.out, markers="cells")
        self.stages: dict[str, tuple[Stage, str]] = {}
        self.tasks: dict[Any, tuple[Any, ...]] = {}

    def add(self, name: str, settings: dict[str, Any], inputs: tuple[Path, ...],
            args: tuple[Any, ...], dropped: tuple[str, ...] = ()) -> None:
        """Plan cell ``name``: ``fn(name, *args)`` unless a record with its key is on disk.
        ``settings`` are everything the result depends on besides the content of ``inputs``.
        ``dropped`` names settings that earlier versions put in the key although the result does
        not depend on them: a record made with them counts as this cell's when its settings,
        those removed, are ``settings`` (its own key, inputs included, still has to hold)."""
        stage = Stage(name, settings, (), lambda: {}, inputs=inputs)
        key = self.runner.key(stage)
        if self.runner.done(stage, key) is None and dropped:
            stage, key = self._recorded_with(stage, key, dropped)
        self.stages[name] = (stage, key)
        if self.runner.done(stage, key) is None:
            self.tasks[name] = (name, *args)

    def _recorded_with(self, stage: Stage, key: str, dropped: tuple[str, ...]) -> tuple[Stage, str]:
        """The recorded cell's stage and key when it differs from ``stage`` only in ``dropped``
        settings; else ``stage`` and ``key`` unchanged."""
        try:
            recorded = json.loads(self.runner.marker(stage.name).read_text())["settings"]
        except (OSError, ValueError, KeyError, TypeError):
            return stage, key
        plain = json.loads(json.dumps(stage.settings, default=str))
        if not isinstance(recorded, dict) or not set(recorded) - set(plain) <= set(dropped) or {
                k: v for k, v in recorded.items() if k not in dropped} != plain:
            return stage, key
        old = Stage(stage.name, recorded, (), lambda: {}, inputs=stage.inputs)
        return old, self.runner.key(old)

    def run(self, fn: Callable[..., dict[str, Any]], workers: int | None = None,
            ray_address: str | None = None, progress: bool = True,
            desc: str = "tasks") -> list[dict[str, Any]]:
        """Run the missing cells (each recorded as it finishes); every finished cell's result,
        in plan order."""
        from tqdm import tqdm

        from enquery.runs.tasks import run_tasks  # loads the process pool only when needed

        bar = tqdm(total=len(self.tasks), desc=desc, disable=not progress)
        for done, result in run_tasks(fn, self.tasks, workers, ray_address):
            stage, key = self.stages[str(done)]
            self.runner.commit(stage, key, result)
            bar.update(1)
        bar.close()
        return self.finished()

    def result(self, name: str) -> dict[str, Any] | None:
        """Cell ``name``'s recorded result (None while it is missing)."""
        return self.runner.done(*self.stages[name])

    def missing(self) -> list[str]:
        """The planned cells with no record on disk, in plan order."""
        return [name for name, (stage, key) in self.stages.items()
                if self.runner.done(stage, key) is None]

    def finished(self) -> list[dict[str, Any]]:
        """Every finished cell's result, in plan order (the missing ones left out)."""
        return [r for stage, key in self.stages.values()
                if (r := self.runner.done(stage, key)) is not None]
