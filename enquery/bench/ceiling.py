"""How fast could an update be on this CPU? Its matrix products alone, replayed, against SB3.

    python -m enquery.bench.ceiling [--threads 1,2] [--updates 200]

Issue 30 asks one alignment run for 3x SB3's ``TD3.train``, pi_raw training for 4x SB3's
``TD3.learn`` and ensemble training for 4x the shipped ensemble's time per step. This measures
the ceiling of any implementation that keeps the recipe (batch 128, the paper's networks, one
gradient step per env step, fp32 on a CPU without bf16 hardware): every matrix product of one
update (forward and backward, each of the two kinds of update that the delayed actor step
alternates) is recorded with its shapes, strides and dtype, then replayed alone, on fresh
tensors, in a loop. Nothing else an update does (sampling, elementwise work, the optimiser,
Python) is in the replay, so ``1 / replay time`` bounds the update rate from above.

Printed per thread count, all in one run: the full update of the project's own path
(:class:`EnsembleTD3`, fp32, fused Adam) for each workload, its products replayed alone, and
the reference each target is stated against, measured in the same run.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.logger import configure
from torch.utils._python_dispatch import TorchDispatchMode

from enquery import paths
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import build_model
from enquery.agents.td3 import TD3Config
from enquery.bench.ensemble import _batch
from enquery.bench.train import sb3_rate
from enquery.checkpoints import CONFIG_FILE, CheckpointError, read_config
from enquery.envs import shaped_config

aten = torch.ops.aten
MATMULS = {aten.mm.default, aten.addmm.default, aten.bmm.default, aten.baddbmm.default}


def shipped_ensemble_ms_per_step(card: Path | None = None) -> float:
    """Milliseconds per env step of the shipped ensemble's recorded training run (its card's
    ``config.json``): issue 30's "current" figure for ensemble training."""
    card = card or paths.ENSEMBLE
    training = read_config(card, kind="td3-ensemble").get("training", {})
    try:
        return float(training["wall_s"]) / int(training["config"]["steps"]) * 1e3
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{card / CONFIG_FILE}: no recorded training wall time and steps "
                              f"({err!r})") from err


class MatmulRecorder(TorchDispatchMode):
    """Records every matrix product dispatched while active: (op, tensor layouts, other args)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[Any, list[Any], dict[str, Any]]] = []

    def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        kwargs = kwargs or {}
        if func in MATMULS:
            layout = [(tuple(a.shape), tuple(a.stride()), a.dtype) if isinstance(a, torch.Tensor)
                      else a for a in args]
            self.calls.append((func, layout, dict(kwargs)))
        return func(*args, **kwargs)


def _fresh(layout: tuple[tuple[int, ...], tuple[int, ...], torch.dtype]) -> torch.Tensor:
    """A tensor of random values with the recorded shape, strides (broadcasts kept) and dtype."""
    shape, stride, dtype = layout
    extent = 1 + sum((n - 1) * s for n, s in zip(shape, stride, strict=True))
    return torch.randn(extent).to(dtype).as_strided(shape, stride)


def replay_seconds(calls: list[tuple[Any, list[Any], dict[str, Any]]], repeats: int) -> float:
    """Seconds per replay of the recorded products (median of 5 timings of ``repeats`` each)."""
    prepared = [(f, [_fresh(a) if isinstance(a, tuple) else a for a in args], kw)
                for f, args, kw in calls]
    with torch.no_grad():
        def once() -> None:
            for f, args, kw in prepared:
                f(*args, **kw)
        for _ in range(3):
            once()
        timings = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(repeats):
                once()
            timings.append((time.perf_counter() - t0) / repeats)
    return float(np.median(timings))


def product_flops(calls: list[tuple[Any, list[Any], dict[str, Any]]]) -> float:
    """FLOPs of the recorded products (2 m k n each; the bias of addmm / baddbmm not counted)."""
    total = 0.0
    for _, args, _ in calls:
        a, b = [x for x in args if isinstance(x, tuple)][-2:]  # (.., m, k) @ (.., k, n)
        total += 2.0 * float(np.prod(a[0])) * b[0][-1]
    return total


def workload(members: int, bc_alpha: float, kappa: float, updates: int
             ) -> tuple[float, float, float]:
    """(full update [s], its products replayed alone [s], GFLOP per update) of one workload."""
    env_cfg, td3 = shaped_config(), TD3Config()
    state = build_model(env_cfg, TD3Config(buffer_size=10)).policy.state_dict()
    ens = EnsembleTD3(members, env_cfg.obs_dim, env_cfg.polar_dim, td3, GMDRConfig(kappa=kappa),
                      env_cfg.distance_scale, bc_alpha=bc_alpha, precision="fp32",
                      optimizer="fused-adam")
    ens.load_members([dict(state)] * members)
    rng = np.random.default_rng(0)
    batches = [_batch(rng, members, td3.batch_size, env_cfg.obs_dim) for _ in range(8)]
    for b in batches:
        ens.update(b)
    recorder = MatmulRecorder()
    with recorder:  # one update with and one without the delayed actor step
        ens.update(batches[0])
        ens.update(batches[1])
    t0 = time.perf_counter()
    for i in range(updates):
        ens.update(batches[i % len(batches)])
    full = (time.perf_counter() - t0) / updates
    products = replay_seconds(recorder.calls, max(updates // 20, 5)) / 2
    return full, products, product_flops(recorder.calls) / 2 / 1e9


def sb3_train_seconds(updates: int) -> float:
    """Seconds per SB3 ``TD3.train`` gradient step with the project's networks (batch 128)."""
    model = build_model(shaped_config(), TD3Config(buffer_size=10_000, learning_starts=0), seed=0)
    model.set_logger(configure(None, []))
    model.learn(TD3Config().batch_size + 64)
    model.train(gradient_steps=5, batch_size=TD3Config().batch_size)
    t0 = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=TD3Config().batch_size)
    return (time.perf_counter() - t0) / updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--learn-steps", type=int, default=600, help="timed TD3.learn env steps")
    args = parser.parse_args()
    ensemble_ms = shipped_ensemble_ms_per_step()
    for threads in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        sb3_update = sb3_train_seconds(args.updates)
        sb3_learn = sb3_rate(args.learn_steps, seed=0)
        rows: list[tuple[str, Callable[[], tuple[float, float, float]], float, float, str]] = [
            ("align (1 run, TD3+BC)", lambda: workload(1, 20.0, 0.0, args.updates),
             1 / sb3_update, 3.0, "SB3 TD3.train updates/s"),
            ("train-raw (1 policy, TD3)", lambda: workload(1, 0.0, 0.0, args.updates),
             sb3_learn, 4.0, "SB3 TD3.learn env steps/s"),
            ("train-ensemble (4 members, GMDR)", lambda: workload(4, 0.0, GMDRConfig().kappa,
                                                                  args.updates),
             1e3 / ensemble_ms, 4.0, "shipped ensemble steps/s"),
        ]
        print(f"\n{threads} thread(s); SB3 TD3.train {1 / sb3_update:.1f} updates/s, "
              f"SB3 TD3.learn {sb3_learn:.1f} env steps/s, shipped ensemble "
              f"{1e3 / ensemble_ms:.1f} steps/s")
        for name, run, reference, target, ref_name in rows:
            full, products, gflop = run()
            print(f"  {name:<34} full update {1 / full:6.1f}/s ({1 / full / reference:4.2f}x)"
                  f"  products alone {1 / products:6.1f}/s ({1 / products / reference:4.2f}x, "
                  f"{gflop / products:5.1f} GFLOP/s, {products / full:4.0%} of the update)"
                  f"  target {target:.0f}x {ref_name} = {target * reference:6.1f}/s")


if __name__ == "__main__":
    main()
