"""d3rlpy's TD3+BC on a buffer written by :mod:`enquery.bench.offline`, in d3rlpy's own
environment (it does not import enquery, so it runs in a venv that has d3rlpy and not the
project):

    PYTHON enquery/bench/d3rlpy_child.py BUFFER.npz UPDATES THREADS

Prints one JSON line: d3rlpy's version and its updates/s (sampling included, as in ours).
The networks are the project's: the paper's two-stream extractor (64-unit polar and lidar
streams of two layers), then 400 x 300 for the actor and for each of the two critics, whose
action joins after the extractor; TD3+BC with batch 128, gamma 0.98, tau 0.005, learning rate
1e-3, actor update every 2nd step, target noise 0.2 clipped at 0.5, alpha 20, as the
alignment's defaults are.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
import time

import d3rlpy
import numpy as np
import torch
from d3rlpy.models.encoders import EncoderFactory, register_encoder_factory
from d3rlpy.models.torch import Encoder, EncoderWithAction
from torch import nn

POLAR_DIM, WIDTH, HIDDEN = 4, 64, (400, 300)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class _TwoStream(nn.Module):
    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.polar = _mlp([POLAR_DIM, WIDTH, WIDTH])
        self.lidar = _mlp([obs_dim - POLAR_DIM, WIDTH, WIDTH])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.polar(x[:, :POLAR_DIM]), self.lidar(x[:, POLAR_DIM:])], dim=1)


class TwoStreamEncoder(Encoder):
    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.streams = _TwoStream(obs_dim)
        self.head = _mlp([2 * WIDTH, *HIDDEN])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.streams(x))


class TwoStreamEncoderWithAction(EncoderWithAction):
    def __init__(self, obs_dim: int, action_size: int) -> None:
        super().__init__()
        self.streams = _TwoStream(obs_dim)
        self.head = _mlp([2 * WIDTH + action_size, *HIDDEN])

    def forward(self, x: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.streams(x), action], dim=1))


@dataclasses.dataclass()
class TwoStreamEncoderFactory(EncoderFactory):
    def create(self, observation_shape: tuple[int, ...]) -> Encoder:
        return TwoStreamEncoder(observation_shape[0])

    def create_with_action(self, observation_shape: tuple[int, ...], action_size: int,
                           discrete_action: bool = False) -> EncoderWithAction:
        return TwoStreamEncoderWithAction(observation_shape[0], action_size)

    @staticmethod
    def get_type() -> str:
        return "enquery_two_stream"


def main() -> None:
    path, updates, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(threads)
    d3rlpy.seed(0)
    register_encoder_factory(TwoStreamEncoderFactory)
    data = np.load(path)
    dataset = d3rlpy.dataset.MDPDataset(
        observations=data["observation"], actions=data["action"], rewards=data["reward"],
        terminals=data["done"] & ~data["timeout"], timeouts=data["timeout"])
    algo = d3rlpy.algos.TD3PlusBCConfig(
        batch_size=128, gamma=0.98, tau=0.005, actor_learning_rate=1e-3,
        critic_learning_rate=1e-3, update_actor_interval=2, target_smoothing_sigma=0.2,
        target_smoothing_clip=0.5, alpha=20.0, actor_encoder_factory=TwoStreamEncoderFactory(),
        critic_encoder_factory=TwoStreamEncoderFactory()).create(device="cpu:0")
    algo.build_with_dataset(dataset)
    buffer = dataset  # MDPDataset is a ReplayBuffer: sample_transition_batch is its sampler
    for _ in range(10):  # warm-up
        algo.update(buffer.sample_transition_batch(128))
    t0 = time.perf_counter()
    for _ in range(updates):
        algo.update(buffer.sample_transition_batch(128))
    rate = updates / (time.perf_counter() - t0)
    params = sum(p.numel() for p in algo.impl.modules.policy.parameters())
    print(json.dumps({"d3rlpy": d3rlpy.__version__, "torch": torch.__version__,
                      "updates_per_s": rate, "actor_parameters": params}))


if __name__ == "__main__":
    main()
