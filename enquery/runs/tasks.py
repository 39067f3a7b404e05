"""Run independent experiment tasks in a local process pool or on a Ray cluster.

Tasks are ``fn(*args)`` with picklable arguments (paths, numbers, config dicts) that return
JSON-able results; results come back as they finish so callers can save each one at once and
resume after a kill. Ray is an optional extra (``pip install -e ".[ray]"``).

Each worker runs its tasks on one torch thread (the thread policy of ``cards/benchmarks.md``):
with torch's default of one thread per core, a worker that evaluates or trains a reward model
while the others run their updates puts more threads than cores on the machine, and on two
cores that made an evaluation 1.6x slower and slowed the other worker's updates with it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any

from enquery.errors import InvalidInputError
from enquery.progress import expect_tasks

Task = tuple[Any, ...]


def run_tasks(fn: Callable[..., Any], tasks: dict[Hashable, Task], workers: int | None = None,
              ray_address: str | None = None) -> Iterator[tuple[Hashable, Any]]:
    """Yield ``(key, fn(*tasks[key]))`` in completion order."""
    if not tasks:
        return
    expect_tasks(len(tasks))  # for a whole-run bar that follows the workers' bars
    if ray_address:
        yield from _run_ray(fn, tasks, ray_address)
        return
    workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    if workers == 1:
        for key, args in tasks.items():
            yield key, fn(*args)
        return
    # spawn: fresh interpreters, no forked pybullet clients or torch thread pools.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=_one_torch_thread) as pool:
        futures = {pool.submit(fn, *args): key for key, args in tasks.items()}
        for future in as_completed(futures):
            yield futures[future], future.result()


def _one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _one_thread_call(fn: Callable[..., Any], *args: Any) -> Any:
    _one_torch_thread()
    return fn(*args)


def _run_ray(fn: Callable[..., Any], tasks: dict[Hashable, Task],
             address: str) -> Iterator[tuple[Hashable, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise InvalidInputError("--ray needs the optional extra: pip install -e '.[ray]'") from exc
    if not ray.is_initialized():
        try:
            ray.init(address=address, log_to_driver=False)
        except Exception as exc:  # ray raises ConnectionError, AuthenticationError, RuntimeError...
            raise InvalidInputError(f"--ray {address}: cannot join the Ray cluster there "
                                    f"({type(exc).__name__}: {str(exc)[:200]})") from None
    remote = ray.remote(num_cpus=1)(_one_thread_call)
    refs = {remote.remote(fn, *args): key for key, args in tasks.items()}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield refs[done[0]], ray.get(done[0])
