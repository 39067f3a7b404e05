"""Training of the raw policy pi_raw: SB3 TD3, periodic batched evaluation, resumable state.

A run folder holds ``state/`` (the resumable training state, rewritten after every
evaluation), ``learning_curve.csv`` and ``.png``, ``policy/`` (the checkpoint of the best
validation evaluation, with its card) and ``replay_buffer.parquet`` (written at the end).

Training runs as ``model.learn`` chunks that end after each evaluation point; the state is
saved between chunks, where every transition is stored and every update done, so a killed
run resumed with ``--resume`` ends with the same weights as an uninterrupted one (same thread
count). Evaluations happen inside the chunk at exact multiples of ``eval_every``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from enquery.agents.policy_io import LoadedPolicy, actor_fn, build_model, save_policy
from enquery.agents.td3 import TD3Config
from enquery.agents.threads import torch_threads
from enquery.agents.training_state import load_training_state, save_training_state
from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import CheckpointError, claim_run_folder, folder_kind
from enquery.datasets.replay_buffer import Transitions, write_replay_buffer
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy
from enquery.fileio import atomic_write
from enquery.limits import check_limits
from enquery.recipes import section
from enquery.viz.learning_curve import plot_learning_curve

CURVE_COLUMNS = ["steps", "wall_s", "success_rate", "collision_rate", "timeout_rate",
                 "mean_return", "min_human_distance"]


RAW_RUN_KIND = "train-raw-run"


@dataclass(frozen=True)
class TrainRawConfig:
    """How pi_raw is trained: steps, seed, the training reward's shaping, periodic validation,
    threads."""
    steps: int = 80_000  # the shipped pi_raw's budget
    # Potential-based progress shaping of the training reward (RewardConfig.progress_shaping):
    # 1 is the shipped pi_raw's setting; the paper trains on its sparse rewards only (0).
    progress_shaping: float = 1.0
    seed: int = 0
    eval_every: int = 5_000
    eval_episodes: int = 50
    eval_seed: int = 1_000  # validation scenes for model selection; reports use another seed
    threads: int = 1

    RECIPES: ClassVar[dict[str, dict[str, Any]]] = {"paper": {"progress_shaping": 0.0}}

    def __post_init__(self) -> None:
        check_limits(self)
        if self.progress_shaping < 0:
            raise InvalidInputError(f"progress_shaping must be >= 0, got {self.progress_shaping}")
        if min(self.steps, self.eval_every, self.eval_episodes, self.threads) < 1 or self.seed < 0:
            raise InvalidInputError(f"steps, eval_every, eval_episodes, threads >= 1 and seed >= "
                                    f"0 needed: {self}")


def training_env(cfg: TrainRawConfig, base: EnvConfig | None = None) -> EnvConfig:
    """The task pi_raw trains on: ``base`` (the paper's) with the config's progress shaping."""
    base = base or EnvConfig()
    return dataclasses.replace(base, rewards=dataclasses.replace(
        base.rewards, progress_shaping=cfg.progress_shaping))


@dataclass(frozen=True)
class TrainRawJob:
    """The config of ``enquery train-raw``: the training run and SB3 TD3's settings."""

    raw: TrainRawConfig = section(TrainRawConfig)
    td3: TD3Config = section(TD3Config)


def raw_policy_card(run: dict[str, Any], env_cfg: EnvConfig, td3_cfg: TD3Config,
                    evaluation: dict[str, Any] | None = None) -> str:
    metrics = {}
    sections = {
        "Training": (
            f"Trained for {run['steps']} environment steps (seed {run['seed']}) in "
            f"{run['wall_s'] / 60:.1f} min of wall time on a 2-core CPU machine. The checkpoint is "
            f"the best of the periodic evaluations on {run['eval_episodes']} validation scenes "
            f"(seed {run['eval_seed']}): step {run['best_step']}, validation SR "
            f"{run['best_success_rate']:.2f}.\n\n![learning curve](learning_curve.png)"),
        "Task": (
            "`enquery/SocialNav-v0` (pybullet): paper rewards (+20 goal, -1.2 collision, -20 "
            "timeout, -2 loop). Progress shaping weight "
            f"{env_cfg.rewards.progress_shaping} (gamma {env_cfg.rewards.shaping_gamma})"
            + (" is a deviation from the paper, which trains on sparse rewards only; see the"
               " project README for why." if env_cfg.rewards.progress_shaping else ".")),
    }
    if evaluation is not None:
        metrics = {k: evaluation[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                              "min_human_distance", "path_length")}
        sections["Evaluation protocol"] = (
            f"Deterministic policy on {evaluation['episodes']} scenes of evaluation seed "
            f"{evaluation['seed']} (not used in training or model selection):\n"
            f"`enquery evaluate <this folder> --evaluation.episodes {evaluation['episodes']} "
            f"--evaluation.seed {evaluation['seed']}`.")
    card = ModelCard(
        title="pi_raw: TD3 social-navigation policy",
        summary=("The raw policy of EnQuery (de Heuvel et al., RO-MAN 2024): SB3 TD3 with the "
                 "two-stream feature extractor (polar goal/human and 30-bin lidar, 2 x 64 each), "
                 "actor and critics 400 x 300. Ensembles start from it and alignment relabels "
                 "its replay buffer."),
        tags=["td3", "pybullet"], metrics=metrics, command=run.get("command", ""),
        hyperparameters={**td3_cfg.to_dict(), "steps": run["steps"], "seed": run["seed"]},
        sections=sections,
    )
    return render_card(card)


def rewrite_raw_card(policy_dir: Path, loaded: LoadedPolicy, evaluation: dict[str, Any]) -> None:
    """Re-render the card of a pi_raw checkpoint with an evaluation (atomic file replace)."""
    run = loaded.meta.get("run")
    if not run:
        raise InvalidInputError(f"{policy_dir / 'config.json'}: no training record to render a card from")
    text = raw_policy_card(run, loaded.env_config, loaded.td3_config, evaluation)
    atomic_write(Path(policy_dir) / "README.md", text)


class _Trainer(BaseCallback):
    def __init__(self, out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config,
                 bar: tqdm, run: dict[str, Any]) -> None:
        super().__init__()
        self.out, self.cfg, self.env_cfg, self.td3_cfg, self.bar, self.run = (
            out, cfg, env_cfg, td3_cfg, bar, run)
        self.nav = NavBatch(env_cfg)
        self.t0 = time.perf_counter() - run.get("wall_s", 0.0)

    def _on_step(self) -> bool:
        self.bar.update(1)
        if self.num_timesteps % self.cfg.eval_every == 0:
            self.evaluate()
        return True

    def evaluate(self) -> None:
        model = self.model
        assert isinstance(model, TD3)
        result, _ = evaluate_policy(actor_fn(model), self.env_cfg, self.cfg.eval_seed,
                                    self.cfg.eval_episodes, batch=self.nav)
        wall = time.perf_counter() - self.t0
        row = [self.num_timesteps, round(wall, 1), result.success_rate, result.collision_rate,
               result.timeout_rate, round(result.mean_return, 4),
               round(result.min_human_distance, 4)]
        with (self.out / "learning_curve.csv").open("a", newline="") as f:
            csv.writer(f).writerow(row)
        plot_learning_curve(self.out / "learning_curve.csv", self.out / "learning_curve.png",
                            "pi_raw training")
        self.bar.set_postfix(sr=result.success_rate, cr=result.collision_rate)
        self.run["wall_s"] = wall
        # Ties go to the later, longer-trained policy.
        if result.success_rate >= self.run.get("best_success_rate", -1.0):
            self.run.update(best_step=self.num_timesteps, best_success_rate=result.success_rate,
                            steps=self.num_timesteps)
            self.save_policy()

    def save_policy(self, evaluation: dict[str, Any] | None = None) -> None:
        model = self.model
        assert isinstance(model, TD3)
        curve = (self.out / "learning_curve.png").read_bytes()
        save_policy(model, self.out / "policy", self.env_cfg, self.td3_cfg,
                    raw_policy_card(self.run, self.env_cfg, self.td3_cfg, evaluation),
                    meta={"run": self.run}, extra_files={"learning_curve.png": curve})


def _drop_curve_rows_after(path: Path, steps: int) -> None:
    """Forget evaluations a killed run made after its last saved state (they are redone)."""
    if not path.is_file():
        return
    rows = list(csv.reader(path.open(newline="")))
    kept = rows[:1] + [r for r in rows[1:] if r and int(r[0]) <= steps]
    if len(kept) != len(rows):
        with path.open("w", newline="") as f:
            csv.writer(f).writerows(kept)


def _without_steps(settings: dict[str, Any]) -> dict[str, Any]:
    return {**settings, "train": {k: v for k, v in settings["train"].items() if k != "steps"}}


def train_raw(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig | None = None,
              td3_cfg: TD3Config | None = None, resume: bool = False, command: str = "",
              overwrite: bool = False) -> Path:
    """Train pi_raw into the run folder ``out``; with ``resume`` continue from ``out/state``.
    ``env_cfg`` defaults to :func:`training_env` (the paper's task with ``cfg``'s shaping); one
    given must carry that shaping.

    A folder holding anything but a train-raw run is refused; restarting an existing run from
    step 0 needs ``overwrite``."""
    out = Path(out)
    env_cfg = env_cfg or training_env(cfg)
    td3_cfg = td3_cfg or TD3Config()
    if env_cfg.rewards.progress_shaping != cfg.progress_shaping:
        raise InvalidInputError(f"the env's progress shaping {env_cfg.rewards.progress_shaping} "
                                f"is not the training config's {cfg.progress_shaping}")
    started = (out / "settings.json").is_file() and folder_kind(out) == RAW_RUN_KIND
    claim_run_folder(out, RAW_RUN_KIND)
    if started and not resume and not overwrite:
        raise CheckpointError(f"{out}: holds a train-raw run; pass --resume to continue it or "
                              "--overwrite to start it again from step 0")
    settings = {"train": dataclasses.asdict(cfg), "env": env_cfg.to_dict(), "td3": td3_cfg.to_dict()}
    model = build_model(env_cfg, td3_cfg, seed=cfg.seed)
    run: dict[str, Any] = {"command": command, **dataclasses.asdict(cfg), "wall_s": 0.0}
    state = out / "state"
    if resume and state.is_dir():
        saved = json.loads((out / "settings.json").read_text())
        # --steps may grow on resume; everything else must match.
        if _without_steps(saved) != _without_steps(json.loads(json.dumps(settings))):
            raise InvalidInputError(f"{out / 'settings.json'}: the run was started with other settings; "
                             "resume with the same arguments or use a new --out")
        run = load_training_state(model, state)["run"]
        if model.num_timesteps > cfg.steps:
            raise InvalidInputError(f"{out / 'state'}: the run is at {model.num_timesteps} steps, "
                                    f"beyond --raw.steps {cfg.steps}; resume with --raw.steps >= "
                                    f"{model.num_timesteps}")
        _drop_curve_rows_after(out / "learning_curve.csv", model.num_timesteps)
    else:
        (out / "settings.json").write_text(json.dumps(settings, indent=2))
        with (out / "learning_curve.csv").open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_COLUMNS)
    run["steps"] = cfg.steps
    remaining = cfg.steps - model.num_timesteps
    bar = tqdm(total=cfg.steps, initial=model.num_timesteps, desc="train-raw", mininterval=2)
    with torch_threads(cfg.threads), bar:
        trainer = _Trainer(out, cfg, env_cfg, td3_cfg, bar, run)
        if remaining <= 0:
            bar.write(f"{out}: already trained for {model.num_timesteps} steps; nothing to do")
        while model.num_timesteps < cfg.steps:
            t = model.num_timesteps
            target = min(cfg.steps, (t // cfg.eval_every + 1) * cfg.eval_every)
            model.learn(target - t, callback=trainer, reset_num_timesteps=False)
            save_training_state(model, state, {"run": run})
        if remaining > 0 and model.num_timesteps % cfg.eval_every:
            trainer.evaluate()
    buf = model.replay_buffer
    assert buf is not None
    n = buf.buffer_size if buf.full else buf.pos
    write_replay_buffer(out / "replay_buffer.parquet", Transitions(
        observation=buf.observations[:n, 0], action=buf.actions[:n, 0],
        reward=buf.rewards[:n, 0], next_observation=buf.next_observations[:n, 0],
        done=buf.dones[:n, 0].astype(bool), timeout=buf.timeouts[:n, 0].astype(bool),
        env_config=env_cfg.to_dict()))
    return out / "policy"
