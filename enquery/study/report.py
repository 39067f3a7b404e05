"""``STUDY/report/``: the study's report (``report.md``, ``report.json``) and its figures."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from enquery.fileio import atomic_path, atomic_write
from enquery.study.agreement import AlphaEstimate
from enquery.study.analysis import StudyAnalysis
from enquery.study.outcomes import MIN_CONSISTENCY
from enquery.study.store import Study


def _save(fig: plt.Figure, path: Path) -> str:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path.name


def _names(a: StudyAnalysis) -> list[str]:
    return [f"{p} (flagged)" if a.outcomes[p].flagged else p for p in a.participants]


def _heat(ax: plt.Axes, data: np.ndarray, rows: list[str], cols: list[str], title: str) -> None:
    im = ax.imshow(data, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    for (i, j), v in np.ndenumerate(data):
        if not np.isnan(v):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if v < 0.6 else "black")
    ax.set_title(title, fontsize=10)
    plt.colorbar(im, ax=ax, fraction=0.046)


def plot_figures(a: StudyAnalysis, out: Path) -> dict[str, str]:
    """The report's four figures, written into ``out``; name -> file name."""
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    n = len(a.participants)
    fig, ax = plt.subplots(figsize=(2.5 + 0.6 * n, 2 + 0.5 * n))
    _heat(ax, a.pairwise, _names(a), a.participants, "share of queries answered alike")
    figs["agreement"] = _save(fig, out / "agreement.png")
    fig, ax = plt.subplots(figsize=(3 + 0.6 * n, 3.2))
    times = [np.asarray(a.outcomes[p].response_ms, float) / 1000 for p in a.participants]
    ax.boxplot([t if len(t) else [np.nan] for t in times], showfliers=True)
    ax.set_xticks(range(1, n + 1), _names(a), rotation=30, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("response time [s]")
    ax.set_title("time from the pair's first frame to the answer", fontsize=10)
    figs["response_times"] = _save(fig, out / "response_times.png")
    fig, ax = plt.subplots(figsize=(3 + 0.45 * len(a.teachers), 2 + 0.5 * n))
    _heat(ax, a.teacher_agreement, _names(a), a.teachers,
          "share of queries answered as the panel teacher would")
    figs["teachers"] = _save(fig, out / "teachers.png")
    if a.models:
        fig, ax = plt.subplots(figsize=(3 + 0.6 * len(a.models), 3.2))
        who = list(a.models)
        acc = [a.models[w].cv_accuracy or np.nan for w in who]
        ax.bar(range(len(who)), acc, color=["tab:gray" if w == "pooled" else "tab:blue"
                                            for w in who])
        ax.axhline(0.5, color="k", lw=0.8, ls="--", label="chance")
        ax.set_xticks(range(len(who)), who, rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_ylabel("held-out accuracy")
        ax.set_title("reward model per participant (leave-pairs-out)", fontsize=10)
        ax.legend(fontsize=8)
        figs["reward_models"] = _save(fig, out / "reward_models.png")
    return figs


def _alpha_text(label: str, e: AlphaEstimate | None) -> str:
    if e is None:
        return f"- {label}: fewer than two participants"
    return (f"- {label}: Krippendorff's alpha (interval) = **{e.alpha:.2f}**, 95 % bootstrap "
            f"interval [{e.low:.2f}, {e.high:.2f}] ({e.raters} participants, {e.units} queries, "
            f"{e.resamples} resamples of the queries)")


def write_report(study: Study, a: StudyAnalysis, command: str = "") -> Path:
    """``STUDY/report/report.md`` with its figures and ``report.json``."""
    out = study.root / "report"
    figs = plot_figures(a, out)
    atomic_write(out / "report.json", json.dumps(a.to_dict(), indent=1) + "\n")
    flagged = [p for p in a.participants if a.outcomes[p].flagged]
    lines = [
        "# Study report", "",
        f"{len(a.participants)} participants, {len(a.query_ids)} queries each. "
        + (f"Flagged by the attention checks: **{', '.join(flagged)}**." if flagged
           else "No participant is flagged by the attention checks."), "",
        "## Agreement between participants", "",
        _alpha_text("not flagged", a.alpha_kept), _alpha_text("everyone", a.alpha_all), "",
        "Alpha is 1 for perfect agreement and 0 for agreement at chance; 'equal' against A or "
        "B counts half a disagreement.", "",
        f"![agreement]({figs['agreement']})", "",
        "## Attention checks and response times", "",
        f"Obvious: clean arrival against collision, answered right. Repeats kept: the same "
        f"choice both times (sides flipped). Flagged: any obvious pair wrong, or fewer than "
        f"{MIN_CONSISTENCY:.0%} of repeats kept.", "",
        "| participant | obvious | repeats kept | skipped | median response | flagged |",
        "| --- | --- | --- | --- | --- | --- |"]
    for p in a.participants:
        o = a.outcomes[p]
        med = f"{np.median(o.response_ms) / 1000:.1f} s" if o.response_ms else "-"
        lines.append(f"| {p} | {o.obvious_correct}/{o.obvious_total} | "
                     f"{o.repeats_kept}/{o.repeats_total} | {o.skipped} | {med} | "
                     f"{'; '.join(o.reasons) or 'no'} |")
    lines += ["", f"![response times]({figs['response_times']})", "",
              "## Whose preference is it?", "",
              "The panel teacher whose labels of the study queries agree most with each "
              "participant's answers.", "",
              "| participant | closest teacher | agreement |", "| --- | --- | --- |"]
    for p in a.participants:
        t, v = a.best_teacher(p)
        lines.append(f"| {p} | {t} | {v:.2f} |")
    lines += ["", f"![teachers]({figs['teachers']})", ""]
    if a.models:
        lines += ["## Reward models", "",
                  "Held-out accuracy: leave-pairs-out cross-validation (each fold's model never "
                  "saw its pairs). Evidence p: the permutation test of the model on all pairs; "
                  "alignment uses a model only when p <= its gate (0.2).", "",
                  "| model | pairs | held-out accuracy | evidence p | folder |",
                  "| --- | --- | --- | --- | --- |"]
        for w, m in a.models.items():
            acc = "-" if m.cv_accuracy is None else f"{m.cv_accuracy:.2f}"
            ev = "-" if m.evidence_p is None else f"{m.evidence_p:.3f}"
            lines.append(f"| {w} | {m.pairs} | {acc} | {ev} | "
                         f"`{Path(m.folder).relative_to(study.root).as_posix()}` |")
        lines += ["", f"![reward models]({figs['reward_models']})", ""]
    if command:
        lines += [f"Made by `{command}`.", ""]
    return atomic_write(out / "report.md", "\n".join(lines))
