"""Which epoch of an alignment run ships: the rules over its validation records, and the
outcome of a run (:class:`AlignedRun`).

A record is one validated epoch (or blend) of one run: its SR, learned return, learned gain
over RAW and, where known, P[better than RAW] under the reward's posterior. The default rule
ships the most aligned record (by a :data:`MEASURES` figure) that keeps the SR floor;
:data:`RAW_EPOCH` means none did and RAW's weights ship.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from enquery.agents.ensemble.batched_nets import StateDict
from enquery.configs.align import EPOCH_RULES, MEASURES
from enquery.errors import InvalidInputError

RAW_EPOCH = 0  # "epoch 0": RAW's own weights, shipped when no epoch is safe
_MEASURE_KEYS = {"return": "learned_return", "gain": "learned_gain"}


def aligned_score(record: dict[str, Any], measure: str = "return") -> float:
    """How aligned a validation record is under ``measure`` (-inf where it is not known: no
    scene that both the record's policy and RAW finished)."""
    if measure not in _MEASURE_KEYS:
        raise InvalidInputError(f"measure must be one of {MEASURES}, got {measure!r}")
    value = record.get(_MEASURE_KEYS[measure])
    return float("-inf") if value is None else float(value)


def choose_epoch(history: list[dict[str, float]], rule: str, raw_success: float | None = None,
                 sr_margin: float = 0.03, improvement_level: float | None = None,
                 measure: str = "return") -> int:
    """The chosen epoch (1-based) of one run's validation ``history``; ties go to the later,
    more aligned epoch. "reward" takes the highest ``measure`` (:data:`MEASURES`) among the
    epochs whose validation SR is at least RAW's minus ``sr_margin`` and, with
    ``improvement_level``, whose recorded
    ``improvement`` (P[better than RAW] under the reward's posterior; None: not known) is at
    least that, and returns :data:`RAW_EPOCH` (ship RAW) when none is; "success" (the
    paper's) takes the best SR, whatever it is."""
    if not history:
        raise InvalidInputError("no epochs to choose from")
    if rule == "reward":
        ranked = ranked_epochs(history, raw_success, sr_margin, improvement_level, measure)
        return ranked[0] if ranked else RAW_EPOCH
    if rule != "success":
        raise InvalidInputError(f"epoch_rule must be one of {EPOCH_RULES}, got {rule!r}")
    return int(max(history, key=lambda h: (h["success_rate"], h["epoch"]))["epoch"])


def ranked_epochs(history: list[dict[str, float]], raw_success: float | None,
                  sr_margin: float = 0.03, improvement_level: float | None = None,
                  measure: str = "return") -> list[int]:
    """The epochs (1-based) that keep the SR floor and pass the improvement check, most
    aligned first (the later on ties): the "reward" rule's choice and what it falls back to."""
    eligible = [h for h in history if is_safe(h, raw_success, sr_margin)
                and improves(h, improvement_level)]
    eligible.sort(key=lambda h: (aligned_score(h, measure), h["epoch"]), reverse=True)
    return [int(h["epoch"]) for h in eligible]


def is_safe(record: dict[str, Any], raw_success: float | None, sr_margin: float) -> bool:
    """Whether a validation record keeps the SR floor (RAW's SR minus ``sr_margin``)."""
    floor = (raw_success if raw_success is not None else 1.0) - sr_margin
    return bool(record["success_rate"] >= floor - 1e-9)


def improves(record: dict[str, Any], confidence: float | None) -> bool:
    """Whether a record passes the improvement check at ``confidence`` (None: off; a record
    without the figure passes)."""
    p = record.get("improvement")
    return confidence is None or p is None or bool(p >= confidence - 1e-12)


def most_aligned(history: list[dict[str, float]], measure: str = "return") -> int:
    """The index of the epoch of highest validation ``measure`` (the later on ties)."""
    return max(range(len(history)), key=lambda e: (aligned_score(history[e], measure), e))


def learned_gain(scorer: Any, trajectories: list[Any], returns: list[float],
                 raw_val: list[Any]) -> float | None:
    """The mean of (learned return - RAW's) over the validation scenes both reach the goal
    (0.0 without a scorer; None when no scene has both)."""
    both = [(r, raw) for t, r, raw in zip(trajectories, returns, raw_val, strict=True)
            if t.outcome == "success" and raw.outcome == "success"]
    if not both:
        return None
    if scorer is None:
        return 0.0
    return float(sum(r - scorer(raw) for r, raw in both) / len(both))


@dataclass(frozen=True)
class AlignedRun:
    """One alignment run's outcome: the chosen weights and epoch, the validation history, and why
    RAW shipped (if it did)."""
    state: StateDict  # SB3 policy state dict of the chosen epoch (RAW's with best_epoch 0)
    best_epoch: int  # RAW_EPOCH: RAW's weights were shipped (see ``shipped_raw``)
    history: list[dict[str, float]]  # per epoch: validation SR, CR, TR, min d_h, learned return
    raw_success_rate: float | None = None  # RAW's validation SR (with the "reward" rule)
    shipped_raw: str | None = None  # why RAW's weights were shipped instead of an epoch
    alpha: float = 1.0  # < 1: the chosen weights are RAW + alpha (epoch - RAW) (``blends``)
    blends: tuple[dict[str, float], ...] = ()  # validation of each blend (with its alpha)
    # The confirmation of what the run chose (AlignConfig.confirm_episodes): seed, episodes,
    # its SR and RAW's there, and whether it passed; None when off or nothing was chosen.
    confirmation: dict[str, Any] | None = None
    lam: float | None = None  # the lambda of this run's reward column (None: AlignConfig.lam)
    # The teacher's check of what the run chose (AlignConfig.teacher_check): its verdicts, the
    # p-value and whether it passed (a failed check ships RAW); None when off or nothing moved.
    teacher_check: dict[str, Any] | None = None

    def chosen(self) -> dict[str, float] | None:
        """The validation record of what ships (None when RAW ships)."""
        if self.best_epoch == RAW_EPOCH:
            return None
        if self.alpha < 1.0:
            return next(b for b in self.blends if b["alpha"] == self.alpha)
        return self.history[self.best_epoch - 1]


def best_over_lambdas(runs: list[AlignedRun], lams: tuple[float, ...],
                      measure: str = "return") -> AlignedRun:
    """Of one reward model's runs at the lambdas ``lams``, the one whose choice has the highest
    validation ``measure`` (the smaller lambda on ties); RAW, with every lambda's reason,
    when each of them shipped RAW."""
    if len(runs) != len(lams):
        raise InvalidInputError(f"{len(runs)} runs for {len(lams)} lambdas")
    tagged = [replace(r, lam=x) for r, x in zip(runs, lams, strict=True)]
    moved = [r for r in tagged if r.best_epoch != RAW_EPOCH]
    if moved:
        return max(moved, key=lambda r: (chosen_score(r, measure), -(r.lam or 0.0)))
    reason = "; ".join(f"at lambda {r.lam:g}: {r.shipped_raw}" for r in tagged)
    return replace(tagged[0], shipped_raw=reason)


def chosen_score(run: AlignedRun, measure: str = "return") -> float:
    """The validation ``measure`` of what the run ships (-inf when RAW ships)."""
    record = run.chosen()
    return aligned_score(record, measure) if record is not None else float("-inf")
