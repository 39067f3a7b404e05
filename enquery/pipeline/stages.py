"""Resumable stages: a stage is done when its marker records the same settings and every output
it names still exists; an unfinished stage's outputs are removed before it runs again, so a
restarted pipeline produces exactly what an uninterrupted one would."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Stage:
    name: str
    settings: dict[str, Any]  # everything the stage's result depends on
    outputs: tuple[str, ...]  # paths relative to the run folder
    run: Callable[[], dict[str, Any]]  # returns a JSON-able summary
    clean: bool = True  # False: the stage resumes its own partial outputs (training runs)


class StageRunner:
    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.markers = self.run_dir / "stages"
        self.markers.mkdir(parents=True, exist_ok=True)
        self.skipped: list[str] = []
        self.ran: list[str] = []

    def marker(self, name: str) -> Path:
        return self.markers / f"{name}.json"

    def done(self, stage: Stage) -> dict[str, Any] | None:
        path = self.marker(stage.name)
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError:
            return None
        same = json.dumps(record.get("settings"), sort_keys=True) == json.dumps(
            stage.settings, sort_keys=True, default=str)
        present = all((self.run_dir / o).exists() for o in stage.outputs)
        return record if same and present else None

    def run(self, stage: Stage) -> dict[str, Any]:
        record = self.done(stage)
        if record is not None:
            self.skipped.append(stage.name)
            return dict(record["summary"])
        self.marker(stage.name).unlink(missing_ok=True)
        for out in stage.outputs if stage.clean else ():
            path = self.run_dir / out
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
        summary = stage.run()
        record = {"settings": json.loads(json.dumps(stage.settings, default=str)),
                  "outputs": list(stage.outputs), "summary": summary}
        tmp = self.marker(stage.name).with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
        with tmp.open("rb") as f:
            os.fsync(f.fileno())
        tmp.replace(self.marker(stage.name))
        self.ran.append(stage.name)
        return summary
