"""Learning-curve figure from a training run's CSV log."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.pyplot as plt

from enquery.errors import InvalidInputError
from enquery.fileio import atomic_path


def plot_learning_curve(csv_path: Path, out: Path, title: str = "") -> Path:
    """The training run's validation SR and return over steps, written to ``out`` (PNG)."""
    with Path(csv_path).open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise InvalidInputError(f"{csv_path}: no evaluation rows to plot")
    steps = [int(r["steps"]) for r in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label in (("success_rate", "success"), ("collision_rate", "collision"),
                       ("timeout_rate", "timeout")):
        ax1.plot(steps, [float(r[key]) for r in rows], marker="o", label=label)
    ax1.set_xlabel("environment steps")
    ax1.set_ylabel("rate on validation scenes")
    ax1.set_ylim(-0.02, 1.02)
    ax1.grid(alpha=0.3)
    ax1.legend()
    ax2.plot(steps, [float(r["mean_return"]) for r in rows], marker="o", color="tab:purple")
    ax2.set_xlabel("environment steps")
    ax2.set_ylabel("mean episode return")
    ax2.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(Path(out)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(out)
