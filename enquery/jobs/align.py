"""The align job: relabel pi_raw's buffer with K reward models, align K runs, evaluate, save."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.agents.policy_io import POLICY_KIND, LoadedPolicy, load_policy, save_policy
from enquery.align.relabel import check_compatible, load_buffer, relabel
from enquery.align.trainer import AlignConfig, AlignedRun, align_policies
from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import check_target
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy
from enquery.hashing import file_sha256, tree_hash
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory


def aligned_card(meta: dict[str, Any], evaluation: dict[str, Any] | None, command: str) -> str:
    cfg = meta["align"]
    history = "\n".join(f"| {h['epoch']} | {h['success_rate']:.2f} | {h['collision_rate']:.2f} | "
                        f"{h['timeout_rate']:.2f} | {h['min_human_distance']:.2f} | "
                        f"{h.get('learned_return', float('nan')):.1f} |"
                        for h in meta["history"])
    cost = cfg.get("step_cost_quantile")
    learned = (f"(R_hat - c), c the {cost:g}-quantile of R_hat over the buffer (a per-step cost)"
               if cost is not None else "R_hat(s, a)")
    update = (f"TD3+BC updates (alpha {cfg['bc_alpha']:g})" if cfg.get("bc_alpha", 0) > 0
              else "TD3 updates")
    if cfg.get("epoch_rule", "success") == "reward":
        rule = (f"highest mean learned return on {cfg['val_episodes']} validation scenes of seed "
                f"{cfg['val_seed']} among the epochs whose validation SR is >= {cfg['sr_floor']:g} x "
                "RAW's; ties to the later epoch")
    else:
        rule = (f"best success rate on {cfg['val_episodes']} validation scenes of seed "
                f"{cfg['val_seed']}; ties to the later epoch")
    sections = {
        "Alignment": (
            f"pi_raw ({meta['raw_policy']}) aligned without new environment interaction: its "
            f"replay buffer {meta['buffer']} relabelled with r* = {cfg['lam']} * {learned} + "
            f"(1 - {cfg['lam']}) * r, R_hat (re-normalised over the buffer) from "
            f"{meta['reward_model']}, then {cfg['epochs']} epochs of {cfg['updates_per_epoch']} "
            f"{update} from all of pi_raw's weights. Chosen epoch: **{meta['best_epoch']}** "
            f"({rule}).\n\n| epoch | val SR | val CR | val TR | val min d_h [m] | learned return |\n"
            "| --- | --- | --- | --- | --- | --- |\n" + history),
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


@dataclass(frozen=True)
class AlignResult:
    """One aligned policy: its chosen epoch, validation history and evaluation."""

    name: str
    best_epoch: int
    history: list[dict[str, float]]
    evaluation: dict[str, Any]
    episode_min_human_distance: list[float]
    outcomes: list[str]
    wall_s: float  # of the K stacked runs together

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def align_with_models(policy_dir: Path, buffer: str | Path,
                      models: list[tuple[str, RewardModel, str]], outs: list[Path],
                      cfg: AlignConfig, eval_seed: int = 2026, eval_episodes: int = 100,
                      command: str = "", progress: bool = True) -> list[AlignResult]:
    """The align job for K reward models at once: relabel pi_raw's buffer with each model
    (``models``: name, model, where it came from), align K stacked runs, evaluate each chosen
    epoch on the scenes of ``eval_seed`` and save it to its folder in ``outs``."""
    # Everything that can be wrong with the inputs is checked before the first update.
    if cfg.val_seed == eval_seed:
        raise InvalidInputError(f"validation seed {cfg.val_seed} equals the evaluation seed")
    if len(models) != len(outs):
        raise InvalidInputError(f"{len(models)} reward models for {len(outs)} output folders")
    raw = load_policy(policy_dir)
    arrays, file, label = load_buffer(buffer)
    obs_dim = arrays["observation"].shape[1]
    if raw.env_config.obs_dim != obs_dim:
        raise InvalidInputError(f"{file}: observations of size {obs_dim}, the policy in {policy_dir} "
                         f"expects {raw.env_config.obs_dim}")
    for _name, model, source in models:
        check_compatible(file, obs_dim, model, Path(source))
    relabelled = relabel(arrays, [m for _, m, _ in models], cfg.lam, cfg.normalisation,
                         cfg.step_cost_quantile)
    runs, wall = align_policies(raw, relabelled, cfg, progress=progress,
                                desc="align " + "+".join(n for n, _, _ in models))
    results = []
    # What was read, by content: the policy's and buffer's files, each reward model's weights.
    read = {"raw_policy_sha256": tree_hash(policy_dir), "buffer_sha256": file_sha256(file)}
    for (name, model, source), run, out in zip(models, runs, outs, strict=True):
        meta = {"raw_policy": paths.shown(policy_dir), "buffer": label, "reward_model": source,
                "reward_model_sha256": model.content_hash(), **read,
                "reward_model_meta": model.meta, "align": cfg.to_dict(), "wall_s": wall}
        evaluation, trajectories = evaluate_and_save(raw, run, out, meta, eval_seed,
                                                     eval_episodes, command)
        results.append(AlignResult(
            name, run.best_epoch, run.history, evaluation,
            [round(t.min_human_distance, 4) for t in trajectories], [t.outcome for t in trajectories],
            round(wall, 1)))
    return results


def run_align(policy_dir: Path, buffer: str, reward_model_dir: Path, out: Path, cfg: AlignConfig,
              eval_seed: int = 2026, eval_episodes: int = 100, command: str = "",
              progress: bool = True, overwrite: bool = False) -> AlignResult:
    check_target(out, POLICY_KIND, overwrite)
    model = RewardModel.load(reward_model_dir)
    return align_with_models(policy_dir, buffer, [("aligned", model, paths.shown(reward_model_dir))],
                             [out], cfg, eval_seed, eval_episodes, command, progress)[0]
