"""The whole-run progress bar of ``enquery pipeline`` and its ETA.

Each stage is weighed by the seconds it is expected to take: its work in its own unit (env
steps of pi_raw, member steps of the ensemble, alignment updates, evaluation episodes, ...)
times the seconds per unit measured on the reference machine (``stage_costs.json``, written by
``python -m enquery.pipeline.eta RUN_DIR ...`` from finished run folders, which record each
stage's wall time). The bar advances through a stage by the bars of the stage's pool workers
(:mod:`enquery.progress`), else by that stage's own progress bar in this process, else by its
elapsed time (capped short of its weight), so that the ETA
moves during a 20-minute stage instead of jumping after it. tqdm divides the weight still to go
by the weight done per second so far, so a machine twice as slow as the reference sees an ETA
twice as long after the first minutes. Stages a resumed run skips leave the total.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from tqdm import tqdm

from enquery.progress import following, stage_fraction

COSTS_FILE = Path(__file__).with_name("stage_costs.json")
FALLBACK_S = 10.0  # a stage the cost table does not know yet


def _methods(cfg: Any) -> int:
    return 2 + int(bool(getattr(cfg, "control", False)))  # EnQ, BL and the control row


# A stage's work in its own unit, from the pipeline config alone (the plan is fixed up front).
UNITS: dict[str, Callable[[Any], float]] = {
    "train_raw": lambda c: c.raw.steps,
    "train_ensemble": lambda c: c.ensemble.members * c.ensemble.steps,
    "enq_queries": lambda c: c.enq.queries,
    "enq_active": lambda c: c.active.rounds * c.active.scenes,
    "bl_queries": lambda c: c.bl.episodes,
    "enq_labels": lambda c: c.enq.queries,
    "bl_labels": lambda c: c.bl.queries,
    "control_labels": lambda c: c.enq.queries,
    "reward": lambda c: 1,
    # Run-updates: EnQ and BL at each N_Q and the control at the smallest, ``repeats`` each.
    "table": lambda c: (2 * len(c.table.queries) + 1) * c.table.repeats
    * c.align.epochs * c.align.updates_per_epoch,
    # Alignment processes run side by side, up to ``workers`` at once.
    "align": lambda c: _methods(c) * c.runs * c.align.epochs * c.align.updates_per_epoch
    / max(1, min(c.workers, _methods(c) * c.runs)),
    "evaluate": lambda c: c.evaluation.episodes * (1 + _methods(c)),
    "streamplots": lambda c: 1 + _methods(c),
    "recording": lambda c: c.record_episodes * (1 + _methods(c)),
    "report": lambda c: 1,
}


def kind(stage: str) -> str:
    """The cost-table entry of ``stage`` (``reward_EnQ`` -> ``reward``)."""
    return "reward" if stage.startswith("reward_") else stage


def units(stage: str, cfg: Any) -> float:
    rule = UNITS.get(kind(stage))
    return float(rule(cfg)) if rule is not None else 1.0


def load_costs(path: Path = COSTS_FILE) -> dict[str, float]:
    """Seconds per unit of each stage kind on the reference machine ({} when absent)."""
    try:
        return {k: float(v) for k, v in json.loads(path.read_text())["s_per_unit"].items()}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def expected_s(stage: str, cfg: Any, costs: dict[str, float]) -> float:
    rate = costs.get(kind(stage))
    return FALLBACK_S if rate is None else max(0.5, rate * units(stage, cfg))


def _inner_fraction(own: tqdm, started: float) -> float | None:
    """The progress of the newest other bar opened since the stage started, if any."""
    newest, fraction = -1.0, None
    try:  # another thread may open a bar meanwhile
        bars = list(getattr(tqdm, "_instances", ()))
    except RuntimeError:
        return None
    for bar in bars:
        if bar is own or getattr(bar, "disable", True) or not bar.total:
            continue
        opened = getattr(bar, "start_t", 0.0)
        if opened >= started - 1e-3 and opened > newest:
            newest, fraction = opened, min(1.0, bar.n / bar.total)
    return fraction


class WholeRunBar:
    """``start(stage)`` / ``finish()`` / ``skip(stage)`` around each stage; a daemon thread
    moves the bar within the stage once a second."""

    def __init__(self, plan: list[tuple[str, float]], enabled: bool) -> None:
        self.weights = dict(plan)
        self.bar = tqdm(total=round(sum(self.weights.values()), 1), disable=not enabled,
                        desc="pipeline", position=0, smoothing=0, mininterval=1,
                        bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed} elapsed, "
                                   "ETA {remaining}")
        self.done = 0.0
        self.current: tuple[str, float, float] | None = None  # stage, weight, start
        self.walls: dict[str, float] = {}
        self.trace: list[tuple[float, float]] = []  # (elapsed s, predicted s still to go)
        self._following = ExitStack()  # the current stage's worker-report folder
        self._reports: Path | None = None
        self._t0 = time.time()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, daemon=True)
        if enabled:
            self._thread.start()

    def start(self, stage: str) -> None:
        with self._lock:
            self.current = (stage, self.weights.get(stage, FALLBACK_S), time.time())
            self._reports = self._following.enter_context(following())  # its workers report here
            self.bar.set_description_str(f"pipeline: {stage}", refresh=True)

    def finish(self, skipped: bool) -> None:
        with self._lock:
            assert self.current is not None
            stage, weight, started = self.current
            self.current = None
            self._following.close()
            self._reports = None
            if skipped:  # done before: neither work this run did nor work left
                self.bar.total = round(max(self.done, self.bar.total - weight), 1)
            else:
                self.walls[stage] = round(time.time() - started, 1)
                self.done += weight
            self.bar.n = round(self.done, 1)
            self.bar.refresh()

    def _tick(self) -> None:
        while not self._stop.wait(1.0):
            with self._lock:
                if self.current is None:
                    continue
                _, weight, started = self.current
                fraction = stage_fraction(self._reports) if self._reports else None
                if fraction is None:  # no worker reports: this process's own newest bar
                    fraction = _inner_fraction(self.bar, started)
                if fraction is None:  # no bar at all: by time, kept short
                    fraction = min(0.9, (time.time() - started) / weight)
                self.bar.n = round(self.done + min(0.99, fraction) * weight, 1)
                self.bar.refresh()
                self._record()

    def _record(self) -> None:
        elapsed = time.time() - self._t0
        if self.bar.n > 0 and (not self.trace or elapsed - self.trace[-1][0] >= 10):
            self.trace.append((round(elapsed, 1),
                               round((self.bar.total - self.bar.n) * elapsed / self.bar.n, 1)))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._following.close()  # a stage that raised
        self.bar.close()


def calibrate(run_dirs: list[Path]) -> dict[str, Any]:
    """Seconds per unit of each stage kind over the stages the run folders ran (their
    ``stages/*.json`` records hold ``wall_s``; units come from each folder's config.json)."""
    from enquery.configuration import from_dict
    from enquery.pipeline.config import PipelineConfig

    totals: dict[str, list[float]] = {}
    for run_dir in run_dirs:
        cfg = from_dict(PipelineConfig, json.loads((run_dir / "config.json").read_text()))
        for marker in sorted((run_dir / "stages").glob("*.json")):
            wall = json.loads(marker.read_text()).get("wall_s")
            if wall is None:
                continue
            entry = totals.setdefault(kind(marker.stem), [0.0, 0.0])
            entry[0] += float(wall)
            entry[1] += units(marker.stem, cfg)
    return {k: w / u for k, (w, u) in sorted(totals.items()) if u > 0}


def main() -> None:
    parser = argparse.ArgumentParser(description="Stage costs for the pipeline's ETA, from run "
                                     "folders that ran the stages (merged into the table).")
    parser.add_argument("run_dirs", nargs="*", type=Path)
    parser.add_argument("--set", action="append", default=[], metavar="KIND=S_PER_UNIT:SOURCE",
                        help="a cost measured elsewhere (a benchmark), with where it comes from")
    parser.add_argument("--out", type=Path, default=COSTS_FILE)
    parser.add_argument("--machine", default="")
    args = parser.parse_args()
    old = json.loads(args.out.read_text()) if args.out.is_file() else {}
    table, sources = dict(old.get("s_per_unit", {})), dict(old.get("sources", {}))
    measured = calibrate(args.run_dirs)
    for k, v in measured.items():
        table[k], sources[k] = v, "run folders: " + ", ".join(p.name for p in args.run_dirs)
    for item in args.set:
        name, _, rest = item.partition("=")
        value, _, source = rest.partition(":")
        table[name], sources[name] = float(value), source.strip()
        measured[name] = float(value)
    record = {"machine": args.machine or old.get("machine", ""),
              "s_per_unit": {k: float(f"{v:.4g}") for k, v in sorted(table.items())},
              "sources": dict(sorted(sources.items()))}
    from enquery.fileio import atomic_write

    atomic_write(args.out, json.dumps(record, indent=1) + "\n")
    for k, v in sorted(measured.items()):
        print(f"{k:>15}: {v:.4g} s per unit ({sources[k]})")


if __name__ == "__main__":
    main()
