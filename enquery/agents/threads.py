"""torch's thread count, set for a block and restored after it (library calls leave the
caller's setting as they found it)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import torch


def resolve_threads(n: int) -> int:
    """A thread count as configured: ``0`` means every core this process may use."""
    if n > 0:
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (None: leave the count alone; 0: every core)."""
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(resolve_threads(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)
