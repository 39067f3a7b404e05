"""Honest resume: a stage is skipped only when nothing it depends on changed and nothing it
wrote was damaged.

A stage's key is the hash of its resolved settings and of the content of every input it reads
(files or folders, earlier stages' outputs included, hashed when the stage is about to run, so a
change anywhere upstream reaches every stage below it). After a stage runs, its marker
``stages/NAME.json`` records the key, the content hash of each output and the stage's summary
(with a hash of its own). A stage is done when the marker's key equals the current key and every
output still has its recorded hash; otherwise its outputs are removed and it runs again. Keys
hold no absolute paths, so a copied run folder resumes where it stopped.

The pipeline runs stages in order (:meth:`StageRunner.run`); the experiment runners, whose
cells run in parallel, use :meth:`StageRunner.done` and :meth:`StageRunner.commit` directly.

A stage built with :func:`declared_stage` names the config fields it reads; its settings (and
so its key) are those fields' values, and its body sees the config through a
:class:`ConfigView` that refuses every other field. So a key cannot miss a setting the stage
uses: reading one it did not declare is an error on the first run.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from enquery.configuration import key_settings
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write
from enquery.hashing import json_hash, slug, tree_hash

Summary = dict[str, Any]


@dataclass(frozen=True)
class Stage:
    name: str
    settings: dict[str, Any]  # every setting the result depends on (JSON-able, no paths)
    outputs: tuple[str, ...]  # paths relative to the run folder
    run: Callable[[], Summary]  # returns a JSON-able summary
    inputs: tuple[Path, ...] = field(default=())  # files / folders read; their content counts
    clean: bool = True  # False: the stage resumes its own partial outputs (training runs)


class ConfigView:
    """The fields ``reads`` of the config ``cfg``, for the stage ``stage``; any other field
    access raises."""

    def __init__(self, cfg: Any, reads: tuple[str, ...], stage: str) -> None:
        object.__setattr__(self, "_view", (cfg, frozenset(reads), stage))

    def __getattr__(self, name: str) -> Any:
        cfg, reads, stage = object.__getattribute__(self, "_view")
        if name in reads:
            return getattr(cfg, name)
        raise AttributeError(f"stage {stage!r} reads config field {name!r}, which it does not "
                             f"declare (it declares {sorted(reads)}): add it to its reads")

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("a config view is read-only")


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return key_settings(value)
    return value


def declared_stage(name: str, cfg: Any, reads: tuple[str, ...], outputs: tuple[str, ...],
                   body: Callable[[Any], Summary], inputs: tuple[Path, ...] = (),
                   extra: dict[str, Any] | None = None, clean: bool = True) -> Stage:
    """A stage whose settings are the config fields it ``reads`` (plus ``extra``: settings
    that are not config fields) and whose ``body`` gets the config as a :class:`ConfigView`
    of those fields."""
    settings = {r: _jsonable(getattr(cfg, r)) for r in reads} | (extra or {})
    return Stage(name, settings, outputs, lambda: body(ConfigView(cfg, reads, name)),
                 inputs=inputs, clean=clean)


class StageRunner:
    def __init__(self, run_dir: Path, markers: str = "stages") -> None:
        self.run_dir = Path(run_dir)
        self.markers = self.run_dir / markers
        self.markers.mkdir(parents=True, exist_ok=True)
        self.skipped: list[str] = []
        self.ran: list[str] = []

    def marker(self, name: str) -> Path:
        if slug(name, limit=200) != name:  # a record always lies inside the run folder
            raise InvalidInputError(f"{name!r}: not a plain stage or cell name")
        return self.markers / f"{name}.json"

    def key(self, stage: Stage) -> str:
        return json_hash({"settings": stage.settings,
                          "inputs": [tree_hash(p) for p in stage.inputs]})

    def done(self, stage: Stage, key: str) -> Summary | None:
        """The recorded summary when ``stage`` with ``key`` is finished and intact, else None."""
        try:
            record = json.loads(self.marker(stage.name).read_text())
            if record["key"] != key or json_hash(record["summary"]) != record["summary_hash"]:
                return None
            outputs = record["outputs"]
        except (OSError, ValueError, KeyError, TypeError):
            return None
        for out in stage.outputs:
            if outputs.get(out) != tree_hash(self.run_dir / out):
                return None
        return dict(record["summary"])

    def _pending(self, name: str) -> Path:
        return self.markers / f".{name}.pending"

    def clear(self, stage: Stage, key: str | None = None) -> None:
        """Remove the marker and the outputs; a stage that resumes its own partial outputs
        (``clean=False``) keeps them only while they were started with the same ``key``."""
        marker, pending = self.marker(stage.name), self._pending(stage.name)
        started = pending.read_text() if pending.is_file() else None
        keep = not stage.clean and not marker.exists() and started in (None, key)
        marker.unlink(missing_ok=True)
        for out in () if keep else stage.outputs:
            path = self.run_dir / out
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()

    def commit(self, stage: Stage, key: str, summary: Summary,
               wall_s: float | None = None) -> None:
        summary = json.loads(json.dumps(summary, default=str))
        record = {"key": key, "settings": json.loads(json.dumps(stage.settings, default=str)),
                  "outputs": {o: tree_hash(self.run_dir / o) for o in stage.outputs},
                  "summary": summary, "summary_hash": json_hash(summary)}
        if wall_s is not None:  # outside the summary: what later stages read stays the same
            record["wall_s"] = round(wall_s, 1)
        atomic_write(self.marker(stage.name), json.dumps(record, indent=2, sort_keys=True) + "\n")

    def run(self, stage: Stage) -> Summary:
        key = self.key(stage)
        summary = self.done(stage, key)
        if summary is not None:
            self.skipped.append(stage.name)
            return summary
        self.clear(stage, key)
        self._pending(stage.name).write_text(key)
        started = time.perf_counter()
        summary = json.loads(json.dumps(stage.run(), default=str))  # as a resumed run reads it
        self.commit(stage, key, summary, time.perf_counter() - started)
        self._pending(stage.name).unlink(missing_ok=True)
        self.ran.append(stage.name)
        return summary
