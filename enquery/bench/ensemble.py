"""Ensemble training cost: N_E members updated together against one after another, in one run.

    python -m enquery.bench.ensemble [--members 4] [--updates 200] [--threads 1] [--repeats 3]

Times GMDR TD3 gradient steps (batch 128, ``--threads`` torch threads) for: all members in one
batched EnsembleTD3 (fp32 with SB3's looped Adam, fp32 with fused Adam, bf16 with fused Adam);
the same members as separate single-member EnsembleTD3s run in sequence
(GMDR needs the others' actions, so each also evaluates the other actors); and SB3's own
TD3.train, once per member. The batched settings' achieved GFLOP/s (counted by
``torch.utils.flop_counter``) are printed next to the matmul peak measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3.common.logger import configure
from torch.utils.flop_counter import FlopCounterMode

from enquery.agents.ensemble.ensemble_td3 import Batch, EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import build_model
from enquery.agents.td3 import TD3Config
from enquery.bench.align import matmul_peak
from enquery.envs import shaped_config


def _batch(rng: np.random.Generator, members: int, size: int, obs_dim: int) -> Batch:
    def t(*shape: int) -> torch.Tensor:
        return torch.as_tensor(rng.uniform(0, 1, shape), dtype=torch.float32)

    return Batch(t(members, size, obs_dim), t(members, size, 2) * 2 - 1, t(members, size, 1),
                 t(members, size, obs_dim), (t(members, size, 1) < 0.05).float())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for all settings")
    parser.add_argument("--repeats", type=int, default=3, help="timings of each setting (median)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    env_cfg, td3 = shaped_config(), TD3Config()
    e, n = args.members, args.updates
    rng = np.random.default_rng(0)
    state = build_model(env_cfg, TD3Config(buffer_size=10)).policy.state_dict()
    gmdr = GMDRConfig()

    sb3 = build_model(env_cfg, TD3Config(buffer_size=10_000, learning_starts=0), seed=0)
    sb3.set_logger(configure(None, []))
    sb3.learn(td3.batch_size + 64)

    def sb3_ensemble_time() -> float:
        """Seconds for one SB3 update per member."""
        t0 = time.perf_counter()
        sb3.train(gradient_steps=n, batch_size=td3.batch_size)
        return (time.perf_counter() - t0) / n * e

    # SB3's time drifts between runs on a shared machine: every setting is timed ``--repeats``
    # times, alternating with SB3, and the figures are medians.
    sb3_times = [sb3_ensemble_time()]
    batch = _batch(rng, e, td3.batch_size, env_cfg.obs_dim)
    ensembles, flops_per_update = {}, {}
    # bf16 twice: with PyTorch's ops for Adam, Polyak and the casts, and with the fused kernels
    # (the same values).
    for precision, optimizer, kernels in (("fp32", "adam", False), ("fp32", "fused-adam", False),
                                          ("bf16", "fused-adam", False), ("bf16", "fused-adam", True)):
        together = EnsembleTD3(e, env_cfg.obs_dim, env_cfg.polar_dim, td3, gmdr,
                               env_cfg.distance_scale, precision=precision, optimizer=optimizer,
                               bf16_kernels=kernels)
        together.load_members([state] * e)
        for _ in range(3):
            together.update(batch)
        counter = FlopCounterMode(display=False)
        with counter:  # one update with and one without the (delayed) actor step
            together.update(batch)
            together.update(batch)
        flops = counter.get_total_flops() / 2
        name = f"batched EnsembleTD3, {precision} {optimizer}" + (
            "" if precision == "fp32" else ", kernels" if kernels else ", torch ops")
        ensembles[name], flops_per_update[name] = together, flops
    timings: dict[str, list[float]] = {name: [] for name in ensembles}
    peak32, peak16 = matmul_peak(torch.float32), matmul_peak(torch.bfloat16)
    for _ in range(args.repeats):
        for name, together in ensembles.items():
            t0 = time.perf_counter()
            for _ in range(n):
                together.update(batch)
            timings[name].append((time.perf_counter() - t0) / n)
            sb3_times.append(sb3_ensemble_time())
    variants = {name: float(np.median(ts)) for name, ts in timings.items()}
    batched = variants["batched EnsembleTD3, fp32 adam"]

    singles = []
    for _ in range(e):
        single = EnsembleTD3(1, env_cfg.obs_dim, env_cfg.polar_dim, td3, GMDRConfig(kappa=0.0),
                             env_cfg.distance_scale)
        single.load_members([state])
        singles.append(single)
    one = _batch(rng, 1, td3.batch_size, env_cfg.obs_dim)
    t0 = time.perf_counter()
    for _ in range(n):
        for i, single in enumerate(singles):
            single.update(one)
            if single.n_updates % td3.policy_delay == 0:  # the others' actions for GMDR
                with torch.no_grad():
                    for j, other in enumerate(singles):
                        if j != i:
                            other.act(one.observations)
    sequential = (time.perf_counter() - t0) / n

    sb3_times.append(sb3_ensemble_time())
    sb3_time = float(np.median(sb3_times))

    print(f"{e} members, batch {td3.batch_size}, {args.threads} torch thread(s); "
          f"ms per ensemble update (SB3: median of {len(sb3_times)}, "
          f"{min(sb3_times) * 1e3:.1f}-{max(sb3_times) * 1e3:.1f} ms)")
    print(f"matmul peak (10 x 128 x 400 @ 400 x 300): fp32 {peak32:.0f} GFLOP/s, bf16 "
          f"{peak16:.0f} GFLOP/s")
    print(f"{'setting':<52}{'ms':>8}{'x batched fp32':>16}{'SB3 / this':>12}{'GFLOP/s':>9}")
    for name, value in (*variants.items(),
                        ("members one after another (GMDR)", sequential),
                        ("SB3 TD3.train once per member (no GMDR)", sb3_time)):
        rate = f"{flops_per_update[name] / value / 1e9:>9.1f}" if name in flops_per_update else ""
        print(f"{name:<52}{value * 1e3:>8.1f}{value / batched:>16.2f}{sb3_time / value:>12.2f}"
              f"{rate}")


if __name__ == "__main__":
    main()
