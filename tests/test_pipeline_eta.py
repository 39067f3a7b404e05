"""The whole-run bar of ``enquery pipeline``: every planned stage is weighed, finished work
counts and skipped work leaves the total, and stage costs come from a run folder's records."""

from __future__ import annotations

from pathlib import Path

import pytest

from enquery.pipeline import eta
from enquery.pipeline.config import preset, resolve
from enquery.pipeline.run import _stages, run_pipeline


@pytest.mark.parametrize("from_scratch", [False, True])
@pytest.mark.parametrize("overrides", [{}, {"table.enabled": "true"}, {"active.enabled": "true"}])
def test_every_planned_stage_has_a_cost_rule(tmp_path: Path, from_scratch: bool,
                                             overrides: dict[str, str]) -> None:
    cfg = resolve("paper", 0, overrides)
    names = [name for name, _ in _stages(tmp_path, cfg, None, from_scratch)]
    assert len(names) == len(set(names))
    assert all(eta.kind(n) in eta.UNITS and eta.units(n, cfg) >= 1 for n in names), names
    costs = eta.load_costs()
    assert all(eta.kind(n) in costs for n in names), sorted(set(map(eta.kind, names)) - set(costs))


def test_the_paper_preset_weighs_more_than_the_main_job() -> None:
    costs = eta.load_costs()
    total = {name: sum(eta.expected_s(n, preset(name), costs)
                       for n, _ in _stages(Path("x"), preset(name), None, True)) for name in
             ("quick", "paper")}
    assert total["paper"] > total["quick"] > 0


def test_finished_work_counts_and_skipped_work_leaves_the_total() -> None:
    bar = eta.WholeRunBar([("a", 10.0), ("b", 30.0), ("c", 60.0)], enabled=False)
    bar.start("a")
    bar.finish(skipped=False)
    assert (bar.bar.n, bar.bar.total) == (10.0, 100.0)
    bar.start("b")
    bar.finish(skipped=True)  # a resumed run's finished stage: no work done, none left
    assert (bar.bar.n, bar.bar.total) == (10.0, 70.0)
    bar.start("c")
    bar.finish(skipped=False)
    bar.close()
    assert bar.bar.n == bar.bar.total == 70.0 and set(bar.walls) == {"a", "c"}


def test_stage_costs_are_calibrated_from_a_run_folder(tmp_path: Path) -> None:
    run_pipeline(tmp_path / "run", preset("tiny"), progress=False)
    measured = eta.calibrate([tmp_path / "run"])
    ran = {eta.kind(p.stem) for p in (tmp_path / "run/stages").glob("*.json")}
    assert set(measured) == ran and all(v >= 0 for v in measured.values())
    assert (tmp_path / "run/eta.json").is_file()
