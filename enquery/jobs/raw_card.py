"""The model card of a pi_raw checkpoint, rendered from its training record."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from enquery.agents.policy_io import LoadedPolicy
from enquery.agents.td3 import TD3Config
from enquery.checkpoints.card import ModelCard, render_card
from enquery.envs.config import EnvConfig
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write


def _trainer_text(run: dict[str, Any]) -> str:
    threads = run.get("threads_used", run.get("threads"))
    if run.get("trainer", "sb3") == "navbatch":
        robots = run["robots"]
        who = "one robot collected" if robots == 1 else f"{robots} robots collected at once"
        how = (f"with the project's TD3 update (fused Adam) while {who} in a NavBatch "
               f"({run['collect_lidar']} lidar), one gradient step per transition")
    else:
        how = "with SB3's `TD3.learn` on one gymnasium env"
    return f"{how}, on {threads} torch thread(s)"


def raw_policy_card(run: dict[str, Any], env_cfg: EnvConfig, td3_cfg: TD3Config,
                    evaluation: dict[str, Any] | None = None, command: str | None = None,
                    extra: dict[str, str] | None = None) -> str:
    """The card of a pi_raw checkpoint: training record, task, and (given) its evaluation;
    ``command`` replaces the recorded command line (today's spelling of an old run's), and
    ``extra`` adds sections (a re-rendered card's recorded notes)."""
    metrics = {}
    sections = {
        "Training": (
            f"Trained for {run['steps']} environment steps (seed {run['seed']}) "
            f"{_trainer_text(run)}, in "
            f"{run['wall_s'] / 60:.1f} min of wall time on a 2-core CPU machine. The checkpoint is "
            f"the best of the periodic evaluations on {run['eval_episodes']} validation scenes "
            f"(seed {run['eval_seed']}): step {run['best_step']}, validation SR "
            f"{run['best_success_rate']:.2f}.\n\n![learning curve](learning_curve.png)"),
        "Task": (
            "`enquery/SocialNav-v0` (pybullet): paper rewards (+20 goal, -1.2 collision, -20 "
            "timeout, -2 loop). Progress shaping weight "
            f"{env_cfg.rewards.progress_shaping} (gamma {env_cfg.rewards.shaping_gamma})"
            + (" is a deviation from the paper, which trains on sparse rewards only; see the"
               " simulator page (docs/simulator.md) for why." if env_cfg.rewards.progress_shaping else ".")),
    }
    if evaluation is not None:
        metrics = {k: evaluation[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                              "min_human_distance", "path_length")}
        sections["Evaluation protocol"] = (
            f"Deterministic policy on {evaluation['episodes']} scenes of evaluation seed "
            f"{evaluation['seed']} (not used in training or model selection):\n"
            f"`enquery evaluate <this folder> --evaluation.episodes {evaluation['episodes']} "
            f"--evaluation.seed {evaluation['seed']}`.")
    sections.update(extra or {})
    card = ModelCard(
        title="pi_raw: TD3 social-navigation policy",
        summary=("The raw policy of EnQuery (de Heuvel et al., RO-MAN 2024): SB3 TD3 with the "
                 "two-stream feature extractor (polar goal/human and 30-bin lidar, 2 x 64 each), "
                 "actor and critics 400 x 300. Ensembles start from it and alignment relabels "
                 "its replay buffer."),
        tags=["td3", "pybullet"], metrics=metrics,
        command=run.get("command", "") if command is None else command,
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
