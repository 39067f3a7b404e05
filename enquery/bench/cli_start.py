"""How fast the command line answers: ``enquery --help``, ``--version`` and commands' own
``--help`` (built from the import-light configs of :mod:`enquery.configs`, with the named
command's module alone), wall time and peak memory of each, median of five runs in fresh
processes; and, for reference in the same run, what importing torch alone costs.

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
    for args in (["--help"], ["--version"], ["align", "--help"], ["evaluate", "--help"],
                 ["pipeline", "--help"]):
        runs = [_run(args) for _ in range(5)]
        print(f"| enquery {' '.join(args)} | {statistics.median(w for w, _ in runs):.2f} | "
              f"{max(m for _, m in runs):.0f} |")
    torch = [_python("import torch") for _ in range(5)]
    print(f"| (reference) python -c 'import torch' | {statistics.median(torch):.2f} | |")


def _python(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
