"""Alignment update throughput against SB3's own ``TD3.train`` on the same relabelled buffer.

    python -m enquery.bench.align [--updates 300] [--runs 10] [--threads 1,2] [--processes 2]
    python -m enquery.bench.align --policy-only --runs 20 --updates 2000   # sustained rates

SB3: pi_raw loaded into a TD3 whose ReplayBuffer holds pi_raw's relabelled transitions,
``model.train(gradient_steps=N, batch_size=128)``. Ours: :class:`EnsembleTD3`'s update loop
(sampling included) for one run and for ``--runs`` alignment runs stacked in one process, in
each precision / optimiser variant (bf16 with PyTorch's ops for Adam, Polyak and the casts, and
with the fused kernels that give the same values). Per thread count it prints run-updates/s, the ratio to SB3
measured in the same run, and the achieved GFLOP/s (counted by ``torch.utils.flop_counter``)
next to the machine's matmul peak measured in the same run (fp32 and bf16). Last, the thread
policy: ``--runs`` bf16 runs as ``--processes`` processes of one thread each (the experiments'
process pools) against one process with that many threads.
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.logger import configure
from torch.utils.flop_counter import FlopCounterMode

from enquery import paths
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import load_policy
from enquery.align.relabel import RelabelledBuffer
from enquery.datasets.replay_buffer import Transitions, load_transitions

# (precision, optimizer, bf16 kernels): the last two differ only in how the bf16 path's Adam,
# Polyak and casts run (PyTorch's ops, or the fused kernels); their values are the same.
VARIANTS = (("fp32", "adam", False), ("fp32", "fused-adam", False), ("bf16", "fused-adam", False),
            ("bf16", "fused-adam", True))


def matmul_peak(dtype: torch.dtype, seconds: float = 1.0) -> float:
    """GFLOP/s of a (10 x 128 x 400) @ (400 x 300) batched product, the layers' shape."""
    x, w = torch.randn(10, 128, 400, dtype=dtype), torch.randn(10, 400, 300, dtype=dtype)
    for _ in range(5):
        torch.bmm(x, w)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        torch.bmm(x, w)
        n += 1
    return 2 * 10 * 128 * 400 * 300 * n / (time.perf_counter() - t0) / 1e9


def sb3_updates_per_s(arrays: Transitions, rewards: np.ndarray, updates: int) -> float:
    n = len(rewards)
    loaded = load_policy(paths.RAW_POLICY, buffer_size=n)
    model = loaded.model
    model.set_logger(configure(None, []))
    rb = model.replay_buffer
    assert rb is not None
    rb.observations[:n, 0] = arrays.observation
    rb.next_observations[:n, 0] = arrays.next_observation
    rb.actions[:n, 0] = arrays.action
    rb.rewards[:n, 0] = rewards
    rb.dones[:n, 0] = arrays.done
    rb.timeouts[:n, 0] = arrays.timeout
    rb.pos, rb.full = 0, True
    model.train(gradient_steps=5, batch_size=loaded.td3_config.batch_size)  # warm-up
    t0 = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=loaded.td3_config.batch_size)
    return updates / (time.perf_counter() - t0)


def ours(arrays: Transitions, rewards: np.ndarray, runs: int, updates: int,
         precision: str, optimizer: str, kernels: bool = True) -> tuple[float, float]:
    """(run-updates/s, FLOPs per update of all runs)."""
    raw = load_policy(paths.RAW_POLICY)
    e, td3 = raw.env_config, raw.td3_config
    ens = EnsembleTD3(runs, e.obs_dim, e.polar_dim, td3, GMDRConfig(kappa=0.0), e.distance_scale,
                      bc_alpha=20.0, precision=precision, optimizer=optimizer, bf16_kernels=kernels)
    ens.load_members([dict(raw.model.policy.state_dict())] * runs)
    buffer = RelabelledBuffer(arrays, np.tile(rewards, (runs, 1)))
    rng = np.random.default_rng(0)
    counter = FlopCounterMode(display=False)
    with counter:  # two updates: one with and one without the (delayed) actor step
        ens.update(buffer.sample(rng, td3.batch_size))
        ens.update(buffer.sample(rng, td3.batch_size))
    flops = counter.get_total_flops() / 2
    for _ in range(5):
        ens.update(buffer.sample(rng, td3.batch_size))
    t0 = time.perf_counter()
    for _ in range(updates):
        ens.update(buffer.sample(rng, td3.batch_size))
    return runs * updates / (time.perf_counter() - t0), flops


def _one_thread_worker(barrier: Any, runs: int, updates: int) -> float:
    torch.set_num_threads(1)
    arrays = load_transitions(paths.DATASETS / "pi_raw_replay_buffer")
    rewards = arrays.reward.astype(np.float32)
    ours(arrays, rewards, runs, 10, "bf16", "fused-adam")  # warm-up
    barrier.wait()  # the processes' timed loops overlap
    return ours(arrays, rewards, runs, updates, "bf16", "fused-adam")[0]


def processes_vs_threads(arrays: Transitions, rewards: np.ndarray, runs: int,
                         updates: int, processes: int) -> tuple[float, float]:
    """(run-updates/s of ``processes`` one-thread processes together, of one process with
    ``processes`` threads), ``runs`` bf16 runs in all."""
    ctx = multiprocessing.get_context("spawn")
    with ctx.Manager() as manager, ProcessPoolExecutor(processes, mp_context=ctx) as pool:
        barrier = manager.Barrier(processes)
        rates = list(pool.map(_one_thread_worker, [barrier] * processes,
                              [runs // processes] * processes, [updates] * processes))
    torch.set_num_threads(processes)
    threaded = ours(arrays, rewards, runs, updates, "bf16", "fused-adam")[0]
    return float(sum(rates)), threaded


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--processes", type=int, default=2, help="0: skip the thread policy")
    parser.add_argument("--policy-only", action="store_true",
                        help="only the thread policy (long --updates: the sustained rates)")
    args = parser.parse_args()
    arrays = load_transitions(paths.DATASETS / "pi_raw_replay_buffer")
    label = arrays.label
    rewards = arrays.reward.astype(np.float32)  # relabelling does not change the cost
    print(f"buffer {label}, {len(rewards)} transitions, batch 128, TD3+BC (alpha 20)")
    for threads in () if args.policy_only else (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        peak32, peak16 = matmul_peak(torch.float32), matmul_peak(torch.bfloat16)
        # SB3's rate drifts by tens of percent between runs on a shared machine: it is measured
        # before and after every variant, and every ratio uses the median of those runs.
        sb3_rates = [sb3_updates_per_s(arrays, rewards, args.updates)]
        rows = []
        for runs in (1, args.runs):
            for precision, optimizer, kernels in VARIANTS:
                n = max(20, args.updates // runs * (2 if runs > 1 else 1))
                rate, flops = ours(arrays, rewards, runs, n, precision, optimizer, kernels)
                name = f"{precision} {optimizer}" + ("" if precision == "fp32" else
                                                     " kernels" if kernels else " torch-ops")
                rows.append((runs, name, rate, rate / runs * flops / 1e9))
                sb3_rates.append(sb3_updates_per_s(arrays, rewards, args.updates))
        sb3 = float(np.median(sb3_rates))
        print(f"\n{threads} thread(s): matmul peak fp32 {peak32:.0f} GFLOP/s, bf16 "
              f"{peak16:.0f} GFLOP/s")
        print(f"  {'SB3 TD3.train':<43} {sb3:7.1f} updates/s   1.00x SB3   (median of "
              f"{len(sb3_rates)}: {min(sb3_rates):.1f}-{max(sb3_rates):.1f})")
        for runs, name, rate, gflops in rows:
            print(f"  ours, {runs:>2} run(s), {name:<26} {rate:7.1f} "
                  f"run-updates/s {rate / sb3:5.2f}x SB3   {gflops:6.1f} GFLOP/s")
    if args.processes > 1:
        procs, threaded = processes_vs_threads(arrays, rewards, args.runs,
                                               args.updates, args.processes)
        print(f"\nthread policy, {args.runs} bf16 runs: {args.processes} processes x 1 thread "
              f"{procs:.1f} run-updates/s, 1 process x {args.processes} threads {threaded:.1f} "
              f"({procs / threaded:.2f}x)")

if __name__ == "__main__":
    main()
