"""Which epoch of an alignment run ships: the rules over its validation records.

A record is one validated epoch (or blend) of one run: its SR, learned return and, where known,
P[better than RAW] under the reward's posterior. The default rule ships the most aligned
record that keeps the SR floor; :data:`RAW_EPOCH` means none did and RAW's weights ship.
"""

from __future__ import annotations

from typing import Any

from enquery.errors import InvalidInputError

EPOCH_RULES = ("success", "reward")
RAW_EPOCH = 0  # "epoch 0": RAW's own weights, shipped when no epoch is safe


def choose_epoch(history: list[dict[str, float]], rule: str, raw_success: float | None = None,
                 sr_margin: float = 0.03, improvement_level: float | None = None) -> int:
    """The chosen epoch (1-based) of one run's validation ``history``; ties go to the later,
    more aligned epoch. "reward" only chooses among epochs whose validation SR is at least
    RAW's minus ``sr_margin`` and, with ``improvement_level``, whose recorded
    ``improvement`` (P[better than RAW] under the reward's posterior; None: not known) is at
    least that, and returns :data:`RAW_EPOCH` (ship RAW) when none is; "success" (the
    paper's) takes the best SR, whatever it is."""
    if not history:
        raise InvalidInputError("no epochs to choose from")
    if rule == "reward":
        eligible = [h for h in history if is_safe(h, raw_success, sr_margin)
                    and improves(h, improvement_level)]
        if not eligible:
            return RAW_EPOCH
        best = max(eligible, key=lambda h: (h["learned_return"], h["epoch"]))
        return int(best["epoch"])
    if rule != "success":
        raise InvalidInputError(f"epoch_rule must be one of {EPOCH_RULES}, got {rule!r}")
    return int(max(history, key=lambda h: (h["success_rate"], h["epoch"]))["epoch"])


def is_safe(record: dict[str, Any], raw_success: float | None, sr_margin: float) -> bool:
    """Whether a validation record keeps the SR floor (RAW's SR minus ``sr_margin``)."""
    floor = (raw_success if raw_success is not None else 1.0) - sr_margin
    return bool(record["success_rate"] >= floor - 1e-9)


def improves(record: dict[str, Any], confidence: float | None) -> bool:
    """Whether a record passes the improvement check at ``confidence`` (None: off; a record
    without the figure passes)."""
    p = record.get("improvement")
    return confidence is None or p is None or bool(p >= confidence - 1e-12)


def most_aligned(history: list[dict[str, float]]) -> int:
    """The index of the epoch of highest validation learned return (the later on ties)."""
    return max(range(len(history)), key=lambda e: (history[e]["learned_return"], e))
