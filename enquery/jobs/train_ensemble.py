"""The train-ensemble job: train, measure diversity and success, save with a card."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from enquery import paths
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.io import ENSEMBLE_KIND, save_ensemble
from enquery.agents.ensemble.selection import BestMembers, SelectionConfig
from enquery.agents.ensemble.train import EnsembleConfig, action_diversity, train_ensemble
from enquery.agents.policy_io import LoadedPolicy, load_policy
from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import check_target
from enquery.configs.jobs import TrainEnsembleJob  # noqa: F401
from enquery.datasets.replay_buffer import Transitions, load_transitions
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.errors import InvalidInputError
from enquery.evaluate.metrics import EvaluationResult
from enquery.evaluate.runner import evaluate_policy


def diversity_states(buffer: Transitions, count: int, seed: int) -> np.ndarray:
    """``count`` observations of the buffer, drawn by ``seed``: where diversity is measured."""
    rng = np.random.default_rng([seed, 0xD1])
    idx = rng.choice(len(buffer), size=min(count, len(buffer)), replace=False)
    return buffer.observation[idx]


def member_actions(members: list[LoadedPolicy], states: np.ndarray) -> np.ndarray:
    return np.stack([m.act(states) for m in members])


def members_diversity(members: list[LoadedPolicy], buffer_path: str | Path, seed: int = 0,
                      count: int = 1000) -> tuple[float, int]:
    """Action diversity of loaded members on ``count`` states of a replay buffer (the measure
    the ensemble's operating point is chosen by); returns it and the number of states."""
    states = diversity_states(load_transitions(buffer_path), count, seed)
    return action_diversity(member_actions(members, states)), len(states)


def evaluate_members(members: list[LoadedPolicy], seed: int, episodes: int,
                     lidar: str = "pybullet") -> tuple[list[EvaluationResult], dict[str, float]]:
    nav = NavBatch(members[0].env_config, lidar=lidar)
    try:
        results = [evaluate_policy(m.act, m.env_config, seed, episodes, batch=nav)[0]
                   for m in members]
    finally:
        nav.close()
    mean = {k: float(np.mean([getattr(r, k) for r in results]))
            for k in ("success_rate", "collision_rate", "timeout_rate", "min_human_distance",
                      "path_length")}
    return results, mean


def buffer_ref(shown: str) -> str:
    """``DATASET@vNNNN`` for a buffer file shown as ``DATASET/versions/vNNNN/FILE`` (else as
    shown): how cards name the dataset version."""
    parts = Path(shown).parts
    if len(parts) >= 3 and parts[-3] == "versions":
        return f"{Path(*parts[:-3]).as_posix()}@{parts[-2]}"
    return shown


def ensemble_card(settings: dict[str, Any], evaluation: dict[str, Any], command: str,
                  extra: dict[str, str] | None = None) -> str:
    """The ensemble's card from its settings and evaluation; ``extra``: more sections (a
    card's recorded notes and figures when it is re-rendered)."""
    per_member = "\n".join(
        f"| {i} | {r['success_rate']:.2f} | {r['collision_rate']:.2f} | {r['timeout_rate']:.2f} | "
        f"{r['min_human_distance']:.2f} |" for i, r in enumerate(evaluation["members"]))
    card = ModelCard(
        title=f"EnQuery ensemble (N_E = {settings['ensemble']['members']}, "
              f"kappa = {settings['gmdr']['kappa']})",
        summary=("TD3 policy ensemble trained with the goal-modulated diversity regulariser "
                 "(GMDR) of EnQuery (de Heuvel et al., RO-MAN 2024). Every member starts from "
                 "pi_raw's weights and replay buffer and collects in its own env instance."),
        tags=["td3", "ensemble", "gmdr"], base_model=settings.get("raw_policy"),
        datasets=[buffer_ref(str(settings["buffer"]))] if settings.get("buffer") else [],
        metrics={"mean_success_rate": evaluation["mean"]["success_rate"],
                 "mean_collision_rate": evaluation["mean"]["collision_rate"],
                 "action_diversity": evaluation["diversity"]},
        command=command,
        hyperparameters={**settings["gmdr"], **settings["ensemble"],
                         "wall_s": settings["training"]["wall_s"]},
        sections={
            "Per-member evaluation": (
                f"Deterministic members on {evaluation['episodes']} scenes of seed "
                f"{evaluation['seed']}; action diversity = mean over members i of "
                f"sum_(j != i) |a_i - a_j|^2 on {evaluation['diversity_states']} states sampled "
                "from pi_raw's replay buffer.\n\n| member | SR | CR | TR | min d_h [m] |\n"
                "| --- | --- | --- | --- | --- |\n" + per_member),
            "Model selection": _selection_text(settings["training"].get("selection")),
            "Trajectories": "![members from three starts](trajectories.png)",
            "Training episodes": str(settings["training"]["episodes"]),
            **(extra or {}),
        },
    )
    return render_card(card)


def _selection_text(selection: dict[str, Any] | None) -> str:
    if not selection or not selection["curve"]:
        return "None: the members after the last training step."
    rows = "\n".join(f"| {c['step']} | " + " | ".join(f"{r:.2f}" for r in c["success_rate"]) + " |"
                     for c in selection["curve"])
    n = len(selection["best_step"])
    return (f"Each member keeps its snapshot of best success rate on {selection['episodes']} "
            f"validation scenes (seed {selection['seed']}, checked every {selection['every']} "
            f"steps; ties to the later one). Selected steps: {selection['best_step']}.\n\n"
            "| step | " + " | ".join(f"member {i}" for i in range(n)) + " |\n"
            "| --- |" + " --- |" * n + "\n" + rows)


def run_train_ensemble(raw_dir: Path, buffer_path: str | Path, out: Path, cfg: EnsembleConfig,
                       gmdr: GMDRConfig, command: str = "", eval_seed: int = 2026,
                       eval_episodes: int = 100, n_diversity: int = 1000,
                       progress: bool = True,
                       selection: SelectionConfig | None = None,
                       overwrite: bool = False) -> dict[str, Any]:
    check_target(out, ENSEMBLE_KIND, overwrite)
    raw = load_policy(raw_dir)
    buffer = load_transitions(buffer_path)
    if buffer.obs_dim != raw.env_config.obs_dim:
        raise InvalidInputError(f"{buffer_path}: observations of size {buffer.obs_dim}, "
                                f"the policy in {raw_dir} expects {raw.env_config.obs_dim}")
    selection = selection or SelectionConfig()
    if selection.seed == eval_seed:
        raise InvalidInputError(f"validation seed {selection.seed} equals the evaluation seed; "
                         "model selection must not see the reported scenes")
    best = BestMembers(selection, raw.env_config)
    ens, info = train_ensemble(raw, buffer, cfg, gmdr, progress=progress, on_step=best)
    best.apply(ens)
    info["selection"] = best.record()
    settings = {"ensemble": dataclasses.asdict(cfg), "gmdr": dataclasses.asdict(gmdr),
                "training": info, "raw_policy": paths.shown(raw_dir),
                "buffer": paths.shown(Path(buffer_path))}
    states = diversity_states(buffer, n_diversity, cfg.seed)
    with torch.no_grad():
        acts = ens.act(torch.as_tensor(states).expand(cfg.members, -1, -1)).numpy()
    diversity = action_diversity(acts)
    members = []
    for i in range(cfg.members):
        member = load_policy(raw_dir)
        member.model.policy.load_state_dict(ens.member_state(i))
        members.append(member)
    results, mean = evaluate_members(members, eval_seed, eval_episodes)
    evaluation = {"seed": eval_seed, "episodes": eval_episodes, "diversity": diversity,
                  "diversity_states": len(states), "mean": mean,
                  "members": [r.to_dict() for r in results]}
    settings["evaluation"] = evaluation
    figure = _trajectory_figure(members, raw.env_config, eval_seed)
    member_card = render_card(ModelCard(
        title="EnQuery ensemble member {member}",
        summary="One TD3 member of an EnQuery ensemble; see the ensemble folder's card."))
    save_ensemble(ens, raw, out, settings, ensemble_card(settings, evaluation, command),
                  member_card, extra_files={"trajectories.png": figure})
    return evaluation


def _trajectory_figure(members: list[LoadedPolicy], config: EnvConfig, seed: int) -> bytes:
    """Paper figure "a3" as PNG bytes: every member from three starts in one room."""
    import io

    import matplotlib.pyplot as plt

    from enquery.envs.scene import evaluation_scenes
    from enquery.viz.ensemble_plot import plot_ensemble_trajectories, three_starts

    room = evaluation_scenes(seed, 1, config)[0]
    starts = three_starts(room, np.random.default_rng(seed), config)
    axes = plot_ensemble_trajectories([m.act for m in members], starts, config,
                                      title="ensemble members from three starts")
    buf = io.BytesIO()
    fig = axes.flat[0].get_figure(root=True)
    assert fig is not None
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
