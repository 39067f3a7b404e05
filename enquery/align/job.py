"""The align job: relabel pi_raw's buffer with one reward model, align, evaluate, save."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from enquery.agents.policy_io import LoadedPolicy, load_policy, save_policy
from enquery.align.relabel import check_compatible, load_buffer, relabel
from enquery.align.trainer import AlignConfig, AlignedRun, align_policies
from enquery.checkpoints.card import ModelCard, render_card
from enquery.evaluate.runner import evaluate_policy
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory


def aligned_card(meta: dict[str, Any], evaluation: dict[str, Any] | None, command: str) -> str:
    cfg = meta["align"]
    history = "\n".join(f"| {h['epoch']} | {h['success_rate']:.2f} | {h['collision_rate']:.2f} | "
                        f"{h['timeout_rate']:.2f} | {h['min_human_distance']:.2f} |"
                        for h in meta["history"])
    sections = {
        "Alignment": (
            f"pi_raw ({meta['raw_policy']}) aligned without new environment interaction: its "
            f"replay buffer {meta['buffer']} relabelled with r* = {cfg['lam']} * R_hat(s, a) + "
            f"(1 - {cfg['lam']}) * r, R_hat from {meta['reward_model']}, then "
            f"{cfg['epochs']} epochs of {cfg['updates_per_epoch']} TD3 updates from all of "
            f"pi_raw's weights. Chosen epoch: **{meta['best_epoch']}** (best success rate on "
            f"{cfg['val_episodes']} validation scenes of seed {cfg['val_seed']}; ties to the "
            "later epoch).\n\n| epoch | val SR | val CR | val TR | val min d_h [m] |\n"
            "| --- | --- | --- | --- | --- |\n" + history),
    }
    metrics: dict[str, float] = {}
    if evaluation is not None:
        metrics = {k: evaluation[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                              "min_human_distance")}
        sections["Evaluation"] = (
            f"Deterministic policy on {evaluation['episodes']} scenes of seed {evaluation['seed']} "
            f"(not used for the epoch choice): SR {evaluation['success_rate']:.2f}, CR "
            f"{evaluation['collision_rate']:.2f}, TR {evaluation['timeout_rate']:.2f}, mean "
            f"min d_h {evaluation['min_human_distance']:.2f} m, path "
            f"{evaluation['path_length']:.2f} m.")
    return render_card(ModelCard(
        title="EnQuery preference-aligned TD3 policy",
        summary=("pi_raw aligned to a learned Bradley-Terry reward by replay-buffer relabelling "
                 "(de Heuvel et al., RO-MAN 2024, section Policy Alignment)."),
        tags=["td3", "aligned", "preference-alignment"], datasets=[meta["buffer"]], metrics=metrics,
        command=command, hyperparameters={**cfg, "wall_s": round(meta["wall_s"], 1)},
        sections=sections))


def save_aligned(raw: LoadedPolicy, run: AlignedRun, out: Path, meta: dict[str, Any],
                 evaluation: dict[str, Any] | None, command: str) -> Path:
    raw.model.policy.load_state_dict(run.state)
    meta = {**meta, "best_epoch": run.best_epoch, "history": run.history,
            "evaluation": evaluation}
    extra = ({"evaluation.json": (json.dumps(evaluation, indent=2) + "\n").encode()}
             if evaluation is not None else None)
    return save_policy(raw.model, out, raw.env_config, raw.td3_config,
                       aligned_card(meta, evaluation, command), meta=meta, extra_files=extra)


def evaluate_and_save(raw: LoadedPolicy, run: AlignedRun, out: Path, meta: dict[str, Any],
                      eval_seed: int, eval_episodes: int,
                      command: str) -> tuple[dict[str, Any], list[Trajectory]]:
    """Evaluate the run's chosen epoch on the scenes of ``eval_seed`` and save it with its card;
    returns the evaluation and the trajectories (for per-episode figures)."""
    raw.model.policy.load_state_dict(run.state)
    result, trajectories = evaluate_policy(raw.act, raw.env_config, eval_seed, eval_episodes)
    evaluation = {"seed": eval_seed, **result.to_dict()}
    save_aligned(raw, run, out, meta, evaluation, command)
    return evaluation, trajectories


def run_align(policy_dir: Path, buffer: str, reward_model_dir: Path, out: Path, cfg: AlignConfig,
              eval_seed: int = 2026, eval_episodes: int = 100, command: str = "",
              progress: bool = True) -> dict[str, Any]:
    # Everything that can be wrong with the inputs is checked before the first update.
    raw = load_policy(policy_dir)
    model = RewardModel.load(reward_model_dir)
    arrays, file, label = load_buffer(buffer)
    check_compatible(file, arrays["observation"].shape[1], model, reward_model_dir)
    if raw.env_config.obs_dim != arrays["observation"].shape[1]:
        raise ValueError(f"{file}: observations of size {arrays['observation'].shape[1]}, the "
                         f"policy in {policy_dir} expects {raw.env_config.obs_dim}")
    if cfg.val_seed == eval_seed:
        raise ValueError(f"validation seed {cfg.val_seed} equals the evaluation seed")
    relabelled = relabel(arrays, [model], cfg.lam, cfg.normalisation)
    runs, wall = align_policies(raw, relabelled, cfg, progress=progress)
    run = runs[0]
    meta = {"raw_policy": str(policy_dir), "buffer": label, "reward_model": str(reward_model_dir),
            "reward_model_meta": model.meta, "align": cfg.to_dict(), "wall_s": wall}
    evaluation, _ = evaluate_and_save(raw, run, out, meta, eval_seed, eval_episodes, command)
    return {"best_epoch": run.best_epoch, "history": run.history, "evaluation": evaluation}
