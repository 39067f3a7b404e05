"""The preference panel's table: per teacher and method, SR, min(d_h), the teacher's win rate
against RAW beside the random-label control's under the same teacher, and the targets."""

from __future__ import annotations

from typing import Any

import numpy as np

from enquery.experiments.panel_config import CONTROL, PanelConfig

# Targets (issue 26): the win rate a teacher's EnQ-15 policies must reach (shorter-path: RAW is
# near its optimum already), the gain over the control, and the SR margin.
WIN_TARGET = {"shorter-path": 0.6}
WIN_DEFAULT, GAIN_TARGET, SR_MARGIN, CONTROL_DH, CONTROL_WIN = 0.75, 0.15, 0.03, 0.15, 0.15


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def _row(runs: list[dict[str, Any]], judges: tuple[str, ...]) -> dict[str, Any]:
    ev = [r["evaluation"] for r in runs]
    dh = [e["min_human_distance"] for e in ev]
    return {
        "runs": len(runs),
        "success_rate": float(np.mean([e["success_rate"] for e in ev])),
        "timeout_rate": float(np.mean([e["timeout_rate"] for e in ev])),
        "min_human_distance": float(np.mean(dh)), "min_human_distance_run_std": float(np.std(dh)),
        "shipped_raw": sum(1 for r in runs if r.get("shipped_raw")),
        "win_rates": {j: _mean([r["win_rates"].get(j) for r in runs]) for j in judges},
        "win_rate_run_std": {j: float(np.std([r["win_rates"][j] for r in runs
                                              if r["win_rates"].get(j) is not None] or [0.0]))
                             for j in judges},
        "predicted_win": _mean([r.get("predicted_win") for r in runs]),
    }


def summarise(cells: list[dict[str, Any]], cfg: PanelConfig) -> dict[str, Any]:
    """Rows of the finished cells (a teacher or the control may be missing)."""
    raw = next(c["evaluation"] for c in cells if c["teacher"] == "RAW")
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in cells:
        if c["teacher"] != "RAW":
            runs.setdefault((c["teacher"], c["method"]), []).extend(c["runs"])
    rows = []
    for (teacher, method), rs in sorted(runs.items()):
        row = {"teacher": teacher, "method": method, **_row(rs, cfg.judging())}
        control = runs.get((CONTROL, method))
        if teacher != CONTROL:
            own = row["win_rates"].get(teacher)
            base = _row(control, cfg.judging())["win_rates"].get(teacher) if control else None
            row.update(win_rate=own, control_win_rate=base,
                       gain=None if own is None or base is None else own - base)
            row["targets_met"] = bool(
                own is not None and own >= WIN_TARGET.get(teacher, WIN_DEFAULT)
                and row["gain"] is not None and row["gain"] >= GAIN_TARGET
                and row["success_rate"] >= raw["success_rate"] - SR_MARGIN - 1e-9)
        else:
            wins = [w for w in row["win_rates"].values() if w is not None]
            row["targets_met"] = bool(
                row["success_rate"] >= raw["success_rate"] - SR_MARGIN - 1e-9
                and abs(row["min_human_distance"] - raw["min_human_distance"]) <= CONTROL_DH
                and all(abs(w - 0.5) <= CONTROL_WIN for w in wins))
        rows.append(row)
    # Cells recorded before 2026-12-24 did not say which arithmetic they trained in.
    precision = sorted({str(c.get("precision_used", "unrecorded")) for c in cells
                        if c["teacher"] != "RAW"})
    return {"config": _plain(cfg), "raw": raw, "rows": rows, "precision_used": precision}


def _plain(cfg: PanelConfig) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(cfg)


def _f(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def render_markdown(summary: dict[str, Any]) -> str:
    raw = summary["raw"]
    lines = [f"RAW: SR {100 * raw['success_rate']:.1f} %, min(d_h) {raw['min_human_distance']:.2f} m.",
             "",
             "| teacher | method | win vs RAW | control's win | gain | SR [%] | TR [%] | "
             "min(d_h) [m] | RAW shipped | targets |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in summary["rows"]:
        if r["teacher"] == CONTROL:
            wins = [w for w in r["win_rates"].values() if w is not None]
            own = (f"{min(wins):.2f}-{max(wins):.2f} (all judges)" if wins else "-")
            ctl = gain = "-"
        else:
            own, ctl, gain = _f(r["win_rate"]), _f(r["control_win_rate"]), _f(r["gain"])
        lines.append(
            f"| {r['teacher']} | {r['method']} | {own} | {ctl} | {gain} | "
            f"{100 * r['success_rate']:.1f} | {100 * r['timeout_rate']:.1f} | "
            f"{r['min_human_distance']:.2f} (± {r['min_human_distance_run_std']:.2f}) | "
            f"{r['shipped_raw']}/{r['runs']} | {'met' if r['targets_met'] else 'not met'} |")
    return "\n".join(lines)
