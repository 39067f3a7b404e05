"""Scale-out: the Ray path gives the same results as the local process pool."""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from enquery import paths
from enquery.experiments.ensemble_grid import GridConfig, run_grid
from enquery.runs.tasks import run_tasks


def _square(x: int) -> int:
    return x * x


def test_local_pool_returns_every_task() -> None:
    assert dict(run_tasks(_square, {i: (i,) for i in range(5)}, workers=2)) == {
        i: i * i for i in range(5)}
    assert dict(run_tasks(_square, {"a": (3,)}, workers=1)) == {"a": 9}


def _torch_threads(_: int) -> int:
    import torch

    return torch.get_num_threads()


def test_pool_workers_run_one_torch_thread() -> None:
    # More torch threads than cores across the workers slows every task (the thread policy).
    assert set(dict(run_tasks(_torch_threads, {i: (i,) for i in range(4)}, workers=2)).values()) == {1}


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[str]:
    pytest.importorskip("ray")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # Ray >= 2.5x requires token authentication; a fresh token for this loopback-only cluster.
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    ray_bin = str(Path(sys.executable).parent / "ray")
    subprocess.run([ray_bin, "start", "--head", f"--port={port}", "--node-ip-address=127.0.0.1",
                    "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                   check=True, capture_output=True, timeout=120)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=60)


@pytest.mark.slow
def test_ray_grid_equals_local_pool(ray_cluster: str, tmp_path: Path) -> None:
    cfg = GridConfig(kappas=(0.0, 0.1), steps=(16,), val_episodes=2)
    local = run_grid(paths.RAW_POLICY, paths.RAW_BUFFER_DATASET, tmp_path / "local", cfg, workers=2)
    remote = run_grid(paths.RAW_POLICY, paths.RAW_BUFFER_DATASET, tmp_path / "ray", cfg,
                      ray_address=ray_cluster)
    assert remote["rows"] == local["rows"]
    assert len(remote["rows"]) == 2
