"""Does the arithmetic change what alignment learns? fp32, bf16, and bf16 with its Q values
in bf16 (the old path), side by side on one machine.

    python -m enquery.bench.precision [--runs 8] [--epochs 3] [--scenes 400]

Each arm aligns ``--runs`` stacked runs of pi_raw on the shipped EnQ reward model
(``cards/reward_enq_oracle``, the same relabelled buffer and seeds in every arm; runs differ
by their batches), ``--epochs`` x 1,000 offline updates, then rolls every run's last epoch out
on ``--scenes`` fresh scenes (seed 1003, planar lidar) beside RAW. It prints, per arm, the mean
SR loss against RAW (points, with its standard error over runs), min(d_h), and the spread of
Q over a 0.1 change of action next to the rounding error of the arm's Q on 4,096 buffer
states: the noise the actor's gradient carries. The arms' training differs in float rounding
only, but TD3 is chaotic, so runs are compared as samples, not pairs.
"""

from __future__ import annotations

import argparse
import time
from contextlib import closing
from typing import Any

import numpy as np
import torch

from enquery import paths
from enquery.agents.ensemble.batched_nets import BatchedCritic
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3, bf16_is_fast
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import LoadedPolicy, load_policy
from enquery.align.relabel import RelabelledBuffer, relabel
from enquery.datasets.replay_buffer import load_transitions
from enquery.envs.batch import NavBatch
from enquery.evaluate.runner import evaluate_policy, evaluate_stacked
from enquery.reward.model import RewardModel

ARMS = (("fp32", True), ("bf16", True), ("bf16", False))  # (precision, fp32 Q head)


def _ensemble(raw: LoadedPolicy, runs: int, precision: str, head: bool) -> EnsembleTD3:
    e = raw.env_config
    ens = EnsembleTD3(runs, e.obs_dim, e.polar_dim, raw.td3_config, GMDRConfig(kappa=0.0),
                      e.distance_scale, bc_alpha=20.0, precision=precision,
                      optimizer="fused-adam")
    critics = [c.net for c in ens._bf16 or ()] + [*(ens._targets_bf16 or ())]
    for net in critics:
        if isinstance(net, BatchedCritic):
            net.fp32_head = head
    ens.load_members([dict(raw.model.policy.state_dict())] * runs)
    return ens


def q_noise(ens: EnsembleTD3, buffer: RelabelledBuffer) -> tuple[float, float]:
    """The std over buffer states of Q(s, a + 0.1) - Q(s, a) in fp32, and of the error the
    arm's pass nets make in it."""
    batch = buffer.sample(np.random.default_rng(0), 4096)
    obs, act = batch.observations, batch.actions
    moved = (act + 0.1).clamp(-1, 1)
    with torch.no_grad():
        exact = (ens.critic.q_values(obs, moved) - ens.critic.q_values(obs, act))[:, 0]
        _, critic = ens._pass_nets()
        cast = ens._inputs
        mine = (critic.q_values(cast(obs), cast(moved)).float()
                - critic.q_values(cast(obs), cast(act)).float())[:, 0]
    return float(exact.std()), float((mine - exact).std())


def run_arm(raw: LoadedPolicy, buffer: RelabelledBuffer, runs: int, epochs: int, scenes: int,
            precision: str, head: bool, raw_trajectories: list[Any], nav: NavBatch
            ) -> dict[str, Any]:
    torch.manual_seed(0)
    rng = np.random.default_rng([0, 0xA11])
    ens = _ensemble(raw, runs, precision, head)
    t0 = time.perf_counter()
    for _ in range(epochs * 1_000):
        ens.update(buffer.sample(rng, raw.td3_config.batch_size))
    wall = time.perf_counter() - t0
    spread, noise = q_noise(ens, buffer)
    results = evaluate_stacked(lambda o: ens.act(torch.as_tensor(o)).numpy(), runs,
                               raw.env_config, 1003, scenes, batch=nav)
    raw_sr = np.mean([t.outcome == "success" for t in raw_trajectories])
    losses = np.array([100 * (raw_sr - r.success_rate) for r, _ in results])
    return {"arm": f"{precision}" + ("" if head or precision == "fp32" else ", bf16 Q head"),
            "loss": float(losses.mean()), "loss_se": float(losses.std(ddof=1) / np.sqrt(runs)),
            "dh": float(np.mean([r.min_human_distance for r, _ in results])),
            "q_spread": spread, "q_noise": noise, "wall_s": wall}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--scenes", type=int, default=400)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    raw = load_policy(paths.RAW_POLICY)
    arrays = load_transitions(paths.RAW_BUFFER_DATASET)
    model = RewardModel.load(paths.CARDS / "reward_enq_oracle")
    buffer = relabel(arrays, [model] * args.runs, [0.25] * args.runs, "buffer", 0.9, "mean",
                     raw.td3_config.gamma)
    print(f"{args.runs} runs x {args.epochs} x 1,000 offline TD3+BC updates per arm; "
          f"{args.scenes} fresh scenes (seed 1003); bf16 in hardware: {bf16_is_fast()}")
    with closing(NavBatch(raw.env_config, lidar="planar")) as nav:
        raw_result, raw_trajectories = evaluate_policy(raw.act, raw.env_config, 1003,
                                                       args.scenes, batch=nav)
        print(f"RAW: SR {100 * raw_result.success_rate:.2f} %, min(d_h) "
              f"{raw_result.min_human_distance:.2f} m")
        for precision, head in ARMS:
            r = run_arm(raw, buffer, args.runs, args.epochs, args.scenes, precision, head,
                        raw_trajectories, nav)
            print(f"  {r['arm']:<20} SR loss vs RAW {r['loss']:5.2f} +- {r['loss_se']:.2f} "
                  f"points, min(d_h) {r['dh']:.2f} m, dQ(da=0.1) spread {r['q_spread']:.4f}, "
                  f"its rounding error {r['q_noise']:.4f}, {r['wall_s']:.0f} s of updates")


if __name__ == "__main__":
    main()
