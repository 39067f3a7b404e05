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
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from enquery.agents.navbatch_td3 import NavBatchTD3
from enquery.agents.policy_io import actor_fn, build_model, save_policy_state
from enquery.agents.td3 import TD3Config
from enquery.agents.threads import resolve_threads, torch_threads
from enquery.agents.training_state import load_training_state, save_training_state
from enquery.checkpoints.folder import CheckpointError, claim_run_folder, folder_kind
from enquery.configs.jobs import TRAINERS, TrainRawConfig, TrainRawJob  # noqa: F401
from enquery.configuration import key_settings
from enquery.datasets.replay_buffer import Transitions, write_replay_buffer
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy
from enquery.jobs.raw_card import raw_policy_card, rewrite_raw_card
from enquery.rollouts.rollout import PolicyFn
from enquery.viz.learning_curve import plot_learning_curve

__all__ = ["TrainRawConfig", "TrainRawJob", "raw_policy_card", "rewrite_raw_card", "train_raw",
           "training_env"]

# Called after a validation evaluation that meets ``stop_at_success`` (or after every one where
# that is 0): (env steps, the evaluation, the policy) -> stop here. The time-to-quality
# benchmark checks its held-out bar with it.
StopRule = Callable[[int, Any, PolicyFn], bool]

CURVE_COLUMNS = ["steps", "wall_s", "success_rate", "collision_rate", "timeout_rate",
                 "mean_return", "min_human_distance"]


RAW_RUN_KIND = "train-raw-run"


def training_env(cfg: TrainRawConfig, base: EnvConfig | None = None) -> EnvConfig:
    """The task pi_raw trains on: ``base`` (the paper's) with the config's progress shaping."""
    base = base or EnvConfig()
    return dataclasses.replace(base, rewards=dataclasses.replace(
        base.rewards, progress_shaping=cfg.progress_shaping))


class _Curve:
    """A run's learning curve and its best-so-far checkpoint, for either trainer: every
    evaluation on the validation scenes adds a row; a new best (ties go to the later, longer-
    trained policy) replaces ``policy/``."""

    def __init__(self, out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config,
                 bar: tqdm, run: dict[str, Any], should_stop: StopRule | None = None) -> None:
        self.out, self.cfg, self.env_cfg, self.td3_cfg, self.bar, self.run = (
            out, cfg, env_cfg, td3_cfg, bar, run)
        self.should_stop, self.stopped = should_stop, False
        self.nav = NavBatch(env_cfg)  # pybullet: the evaluation reference
        self.t0 = time.perf_counter() - run.get("wall_s", 0.0)

    def evaluate(self, policy: PolicyFn, steps: int,
                 weights: Callable[[], dict[str, torch.Tensor]], updates: int) -> None:
        result, _ = evaluate_policy(policy, self.env_cfg, self.cfg.eval_seed,
                                    self.cfg.eval_episodes, batch=self.nav)
        wall = time.perf_counter() - self.t0
        row = [steps, round(wall, 1), result.success_rate, result.collision_rate,
               result.timeout_rate, round(result.mean_return, 4),
               round(result.min_human_distance, 4)]
        with (self.out / "learning_curve.csv").open("a", newline="") as f:
            csv.writer(f).writerow(row)
        plot_learning_curve(self.out / "learning_curve.csv", self.out / "learning_curve.png",
                            "pi_raw training")
        self.bar.set_postfix(sr=result.success_rate, cr=result.collision_rate)
        self.run["wall_s"], self.run["updates"] = wall, updates
        bar_met = result.success_rate >= self.cfg.stop_at_success
        self.stopped = bool(self.cfg.stop_at_success > 0 or self.should_stop) and bar_met and (
            self._confirmed(steps, policy)) and (
            self.should_stop is None or self.should_stop(steps, result, policy))
        if self.stopped:
            self.run["stopped_at"] = steps
            self.bar.write(f"train-raw: stopped at {steps} steps (validation SR "
                           f"{result.success_rate:.2f} >= {self.cfg.stop_at_success})")
        # A stopped run keeps the policy that met the bar, whatever came before it.
        if self.stopped or result.success_rate >= self.run.get("best_success_rate", -1.0):
            self.run.update(best_step=steps, best_success_rate=result.success_rate, steps=steps)
            curve = (self.out / "learning_curve.png").read_bytes()
            save_policy_state(weights(), self.out / "policy", self.env_cfg, self.td3_cfg,
                              raw_policy_card(self.run, self.env_cfg, self.td3_cfg),
                              meta={"run": self.run}, extra_files={"learning_curve.png": curve})

    def _confirmed(self, steps: int, policy: PolicyFn) -> bool:
        """The stop's second look: the policy meets the bar on fresh scenes too (recorded)."""
        cfg = self.cfg
        if cfg.stop_at_success <= 0 or cfg.stop_confirm_episodes == 0:
            return True
        check, _ = evaluate_policy(policy, self.env_cfg, cfg.stop_confirm_seed,
                                   cfg.stop_confirm_episodes, batch=self.nav)
        self.run.setdefault("stop_confirmations", []).append(
            {"steps": steps, "success_rate": check.success_rate,
             "min_human_distance": round(check.min_human_distance, 4)})
        return check.success_rate >= cfg.stop_at_success

    def close(self) -> None:
        self.nav.close()


class _SB3Callback(BaseCallback):
    """Evaluates inside SB3's ``learn`` at exact multiples of ``eval_every``."""

    def __init__(self, curve: _Curve) -> None:
        super().__init__()
        self.curve = curve

    def _on_step(self) -> bool:
        self.curve.bar.update(1)
        if self.num_timesteps % self.curve.cfg.eval_every == 0:
            self.evaluate()  # the chunk's last step: a stop takes effect after it is stored
        return True

    def evaluate(self) -> None:
        model = self.model
        assert isinstance(model, TD3)
        self.curve.evaluate(actor_fn(model), self.num_timesteps,
                            lambda: dict(model.policy.state_dict()), model._n_updates)


def _training_td3(cfg: TrainRawConfig, td3_cfg: TD3Config) -> TD3Config:
    """The TD3 settings pi_raw trains with: ``td3_cfg`` with the run's own actor rate, if any.
    What is saved with the policy stays ``td3_cfg``, the settings its fine-tuning uses."""
    if cfg.actor_learning_rate is None:
        return td3_cfg
    return dataclasses.replace(td3_cfg, actor_learning_rate=cfg.actor_learning_rate)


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


def _check_resume_steps(out: Path, cfg: TrainRawConfig, at: int) -> None:
    if at > cfg.steps:
        raise InvalidInputError(f"{out / 'state'}: the run is at {at} steps, beyond --raw.steps "
                                f"{cfg.steps}; resume with --raw.steps >= {at}")
    _drop_curve_rows_after(out / "learning_curve.csv", at)


def _learn_sb3(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config,
               run: dict[str, Any], resume: bool, should_stop: StopRule | None) -> Transitions:
    """SB3's ``TD3.learn`` in chunks that end after each evaluation point, the state saved
    between chunks."""
    model = build_model(env_cfg, _training_td3(cfg, td3_cfg), seed=cfg.seed)
    state = out / "state"
    if resume and state.is_dir():
        run.update(load_training_state(model, state)["run"])
        _check_resume_steps(out, cfg, model.num_timesteps)
    run["steps"] = cfg.steps
    remaining = cfg.steps - model.num_timesteps
    bar = tqdm(total=cfg.steps, initial=model.num_timesteps, desc="train-raw", mininterval=2)
    with bar:
        curve = _Curve(out, cfg, env_cfg, td3_cfg, bar, run, should_stop)
        callback = _SB3Callback(curve)
        if remaining <= 0:
            bar.write(f"{out}: already trained for {model.num_timesteps} steps; nothing to do")
        while model.num_timesteps < cfg.steps:
            t = model.num_timesteps
            target = min(cfg.steps, (t // cfg.eval_every + 1) * cfg.eval_every)
            model.learn(target - t, callback=callback, reset_num_timesteps=False)
            save_training_state(model, state, {"run": run})
            if curve.stopped:
                break
        if remaining > 0 and model.num_timesteps % cfg.eval_every and not curve.stopped:
            callback.evaluate()
        curve.close()
    buf = model.replay_buffer
    assert buf is not None
    n = buf.buffer_size if buf.full else buf.pos
    return Transitions(
        observation=buf.observations[:n, 0], action=buf.actions[:n, 0],
        reward=buf.rewards[:n, 0], next_observation=buf.next_observations[:n, 0],
        done=buf.dones[:n, 0].astype(bool), timeout=buf.timeouts[:n, 0].astype(bool),
        env_config=env_cfg.to_dict())


def _learn_navbatch(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config,
                    run: dict[str, Any], resume: bool, should_stop: StopRule | None) -> Transitions:
    """:class:`NavBatchTD3` up to each evaluation point, then the evaluation, then the state."""
    learner = NavBatchTD3(env_cfg, _training_td3(cfg, td3_cfg), cfg.seed, cfg.steps, robots=cfg.robots,
                          lidar=cfg.collect_lidar, updates_per_step=cfg.updates_per_step,
                          precision=cfg.precision, saturation_penalty=cfg.saturation_penalty)
    try:  # the pybullet clients of the learner's batches, on any exit (a refused resume too)
        _navbatch_loop(out, cfg, env_cfg, td3_cfg, run, resume, learner, should_stop)
    finally:
        learner.close()
    return learner.buffer.transitions(env_cfg.to_dict())


def _navbatch_loop(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config,
                   run: dict[str, Any], resume: bool, learner: NavBatchTD3,
                   should_stop: StopRule | None) -> None:
    state = out / "state"
    if resume and state.is_dir():
        run.update(learner.load_state(state)["run"])
        _check_resume_steps(out, cfg, learner.num_timesteps)
    run["steps"] = cfg.steps
    bar = tqdm(total=cfg.steps, initial=learner.num_timesteps, desc="train-raw (navbatch)",
               mininterval=2)
    curve = _Curve(out, cfg, env_cfg, td3_cfg, bar, run, should_stop)
    try:
        with bar:
            if learner.num_timesteps >= cfg.steps:
                bar.write(f"{out}: already trained for {learner.num_timesteps} steps; nothing to do")
            while learner.num_timesteps < cfg.steps:
                t = learner.num_timesteps
                target = min(cfg.steps, (t // cfg.eval_every + 1) * cfg.eval_every)
                learner.learn(target - t, on_chunk=bar.update)
                curve.evaluate(learner.act, learner.num_timesteps, learner.state_dict,
                               learner.ens.n_updates)
                run["episodes"] = dict(learner.episodes)
                learner.save_state(state, {"run": run})
                if curve.stopped:
                    break
    finally:  # the evaluation batch's pybullet clients
        curve.close()


def train_raw(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig | None = None,
              td3_cfg: TD3Config | None = None, resume: bool = False, command: str = "",
              overwrite: bool = False, should_stop: StopRule | None = None) -> Path:
    """Train pi_raw into the run folder ``out``; with ``resume`` continue from ``out/state``.
    ``env_cfg`` defaults to :func:`training_env` (the paper's task with ``cfg``'s shaping); one
    given must carry that shaping. ``cfg.trainer`` picks SB3's ``TD3.learn`` or the NavBatch
    trainer; both resume exactly and write the same folder layout. ``should_stop`` (see
    :data:`StopRule`) may end the run at a validation evaluation.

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
    settings = {"train": key_settings(cfg), "env": env_cfg.to_dict(), "td3": td3_cfg.to_dict()}
    resuming = resume and (out / "state").is_dir()
    if resuming:
        saved = json.loads((out / "settings.json").read_text())
        # --steps may grow on resume; everything else must match.
        if _without_steps(saved) != _without_steps(json.loads(json.dumps(settings))):
            raise InvalidInputError(f"{out / 'settings.json'}: the run was started with other "
                                    "settings; resume with the same arguments or use a new --out")
    else:
        (out / "settings.json").write_text(json.dumps(settings, indent=2))
        with (out / "learning_curve.csv").open("w", newline="") as f:
            csv.writer(f).writerow(CURVE_COLUMNS)
    threads = resolve_threads(cfg.threads)
    run: dict[str, Any] = {"command": command, **dataclasses.asdict(cfg), "wall_s": 0.0,
                           "threads_used": threads}
    learn = _learn_navbatch if cfg.trainer == "navbatch" else _learn_sb3
    with torch_threads(threads):
        transitions = learn(out, cfg, env_cfg, td3_cfg, run, resuming, should_stop)
    write_replay_buffer(out / "replay_buffer.parquet", transitions)
    return out / "policy"
