"""How fast the command line answers: ``enquery --help``, ``--version`` and one command's
``--help`` (which loads torch and the command modules), wall time and peak memory of each,
median of five runs in fresh processes.

    python -m enquery.bench.cli_start
"""

from __future__ import annotations

import resource
import shutil
import statistics
import subprocess
import sys
import time


def _run(args: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS MiB) of ``enquery ARGS`` in a fresh process."""
    exe = shutil.which("enquery")
    command = [exe, *args] if exe else [sys.executable, "-m", "enquery.cli", *args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return wall, max(peak, before) / 1024


def main() -> None:
    print("| command | wall [s] (median of 5) | peak RSS [MiB] |")
    print("| --- | --- | --- |")
    for args in (["--help"], ["--version"], ["evaluate", "--help"]):
        runs = [_run(args) for _ in range(5)]
        print(f"| enquery {' '.join(args)} | {statistics.median(w for w, _ in runs):.2f} | "
              f"{max(m for _, m in runs):.0f} |")


if __name__ == "__main__":
    main()
