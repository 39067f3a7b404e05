"""The train-reward and score jobs."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import check_target
from enquery.configs.jobs import RewardJob  # noqa: F401
from enquery.datasets.pool import read_pool
from enquery.datasets.replay_buffer import DatasetError
from enquery.datasets.versions import parse_ref
from enquery.errors import InvalidInputError
from enquery.queries.dataset import read_labels
from enquery.reward.diagnostics import diagnose
from enquery.reward.features import PATH_COLUMN, feature_names
from enquery.reward.model import REWARD_KIND, RewardModel
from enquery.reward.train import RewardTrainConfig, evaluate, split, train_reward_model
from enquery.rollouts.trajectory import Trajectory

_ref = parse_ref


DIAGNOSTIC_STATES = 20_000


@dataclass(frozen=True)
class RewardResult:
    """What train-reward measured: test accuracy, pairs, best epoch, the label snapshot,
    diagnostics."""
    test_accuracy: float | None  # None: no strict (0 or 1) test label to score
    test_pairs: int
    best_epoch: int | list[int]
    trained_on: dict[str, str]
    diagnostics: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The result as a JSON-able dict."""
        return asdict(self)


def diagnostic_states(buffer: str | Path | None, obs_dim: int, seed: int,
                      fallback: list[Trajectory]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """States, actions and d_h [m] to diagnose a reward model on: ``DIAGNOSTIC_STATES`` random
    transitions of a replay buffer (default pi_raw's shipped one), or the given trajectories'
    steps when no buffer of that observation size is at hand."""
    from enquery.datasets.replay_buffer import load_transitions
    from enquery.envs.config import EnvConfig

    try:
        buf = load_transitions(buffer if buffer is not None else paths.RAW_BUFFER_DATASET)
        if buf.obs_dim == obs_dim:
            rng = np.random.default_rng([seed, 0xD1A6])
            n = len(buf)
            idx = np.sort(rng.choice(n, size=min(DIAGNOSTIC_STATES, n), replace=False))
            obs = buf.observation[idx]
            return obs, buf.action[idx], EnvConfig().human_distance(obs), buf.label
    except (DatasetError, paths.ArtefactsNotFoundError):
        if buffer is not None:
            raise
    obs = np.concatenate([t.observations[:-1] for t in fallback])
    act = np.concatenate([t.actions for t in fallback])
    d_h = np.concatenate([t.human_distance[:-1] for t in fallback])
    return obs, act, d_h, "the test segments"


def _model_sections(model: RewardModel, cfg: RewardTrainConfig) -> tuple[str, dict[str, str]]:
    """The card's summary of the model's form, and its sections on the learnt weights and the
    labels' evidence."""
    evidence = model.meta.get("evidence")
    sections: dict[str, str] = {}
    names = feature_names(model.nets[0].config.path_feature, model.nets[0].config.clearance_radius)
    if cfg.inputs == "features":
        summary = ("Bradley-Terry reward model, linear over the navigation features "
                   "(enquery.reward.features), its L2 strength chosen by leave-one-out "
                   "cross-validation on the labels; output normalised to mean 0, std 1 over the "
                   "training states.")
        weights = model.nets[0].linear.weight.detach()[0] / model.nets[0].feature_scale
        sections["Learnt weights"] = (
            "Per-step reward per unit of each feature (member 0, before the output "
            "normalisation):\n\n| feature | weight |\n| --- | --- |\n" + "\n".join(
                f"| {name} | {w:+.4f} |" for name, w in zip(names, weights.tolist(),
                                                            strict=True)))
    else:
        summary = ("Bradley-Terry reward model with the critic's architecture (two-stream "
                   "extractor, 400 x 300, one output), output normalised to mean 0, std 1 over "
                   "the training states.")
    if isinstance(evidence, dict):
        acc = evidence.get("cv_accuracy")
        sections["Evidence of a preference"] = (
            f"Cross-validated on the {evidence['pairs']} training pairs: log-likelihood gain "
            f"over chance {evidence['cv_gain']:+.3f} nats per pair, accuracy "
            f"{'n/a' if acc is None else f'{acc:.2f}'}, L2 strength {evidence['alpha']:g}"
            + (f", on the feature `{names[int(evidence['column'])]}` alone (chosen "
               "among single-feature models and the all-feature one)"
               if evidence.get("column") is not None else "")
            + (" (the path model, applied as the detour v (1 - cos b_g))"
               if evidence.get("column") == PATH_COLUMN and evidence.get("path_model") == "detour"
               and names[PATH_COLUMN] == "speed" else "") + "; "
            f"permutation p-value **{evidence['p_value']:.3f}** over "
            f"{evidence['permutations']} label permutations"
            + (" (the test's selection included the one-feature models"
               + (", and as probes the obstacle intrusion within "
                  + ", ".join(f"{r:g}" for r in evidence["probe_radii"]) + " m"
                  if evidence.get("probe_radii") else "") + ")"
               if evidence.get("single_features") in ("test", "select") else "")
            + ". The alignment uses this model "
            "only when p is at most its `evidence_gate` (default 0.2); otherwise RAW ships.")
    return summary, sections


def reward_card(model: RewardModel, cfg: RewardTrainConfig, source: dict[str, Any],
                accuracy: float | None, train_pairs: int, tested_on: str, command: str,
                diagnosis: str, history: str) -> str:
    """The reward model's card: its form and evidence, diagnostics, training history."""
    summary, sections = _model_sections(model, cfg)
    return render_card(ModelCard(
        title="EnQuery reward model R_hat(s, a)", library="enquery",
        summary=summary,
        tags=["reward-model", "bradley-terry"],
        datasets=[f"{source['dataset']}@{source['version']}"], lineage={"trained_on": source},
        usage=("```python\nimport enquery\n\nrm = enquery.load_reward_model(\"THIS_FOLDER\")\n"
               "rm.score(trajectory)               # R_hat per step\n"
               "rm.preference_probability(a, b)   # Bradley-Terry P[a preferred]\n```"),
        metrics={} if accuracy is None else {"test_accuracy": accuracy},
        metrics_dataset=tested_on, command=command,
        hyperparameters={**asdict(cfg), "best_epoch": model.meta["best_epoch"],
                         "train_pairs": train_pairs},
        sections={
            **sections,
            "Diagnostics": ("What the model learnt, on states it was not trained on (see "
                            "`enquery.reward.diagnostics`): a large speed effect with a small "
                            "d_h correlation is the speed shortcut.\n\n" + diagnosis),
            "Training history": history},
    ))


def run_train_reward(preferences: str, out: Path, cfg: RewardTrainConfig | None = None,
                     test_preferences: str | None = None, test_fraction: float = 0.2,
                     command: str = "", overwrite: bool = False,
                     diagnostic_buffer: str | Path | None = None, diagnostics: bool = True,
                     progress: Callable[[str], None] | None = None) -> RewardResult:
    """Train R_hat on a label dataset (DATASET[@vNNNN]) and save it with its card; test on
    ``test_preferences`` or on a held-out ``test_fraction`` of the labels, and diagnose what it
    learnt on replay-buffer states (:mod:`enquery.reward.diagnostics`; ``diagnostics=False``
    skips that, about 40 % of the time). ``progress`` gets a line per step."""
    say = progress or (lambda _: None)
    cfg = cfg or RewardTrainConfig()
    check_target(out, REWARD_KIND, overwrite)
    seed = cfg.seed
    path, version = _ref(preferences)
    prefs = read_labels(path, version)
    pairs = prefs.pairs()
    if not pairs:
        raise InvalidInputError(f"{prefs.version.path}: no labelled pairs")
    if test_preferences:
        tpath, tversion = _ref(test_preferences)
        test = read_labels(tpath, tversion).pairs()
        train = pairs
    else:
        train, test = split(pairs, test_fraction, np.random.default_rng([seed, 0x7E]))
    source = {"dataset": paths.shown(path), "version": prefs.version.name,
              "content_hash": prefs.version.content_hash}
    say(f"training on {len(train)} labelled pairs ({cfg.inputs} inputs, {cfg.ensemble} "
        f"model(s))")
    model, history = train_reward_model(train, cfg, meta={"trained_on": source})
    result = evaluate(model, test) if test else {"loss": float("nan"), "accuracy": float("nan")}
    accuracy = None if math.isnan(result["accuracy"]) else result["accuracy"]
    segments = [t for a, b, _ in train for t in (a, b)]
    found: dict[str, Any] = {}
    diagnosis = "Skipped (`--no-diagnostics`)."
    if diagnostics:
        say("diagnosing what it learnt on replay-buffer states")
        obs, act, d_h, state_source = diagnostic_states(
            diagnostic_buffer, model.obs_dim, seed, [t for a, b, _ in test or train for t in (a, b)])
        report = diagnose(model, obs, act, d_h, state_source, segments)
        found, diagnosis = report.to_dict(), report.markdown()
    model.meta.update(test_accuracy=accuracy, test_pairs=len(test),
                      diagnostics=found or None)
    card = reward_card(model, cfg, source, accuracy, len(train),
                       paths.shown(Path(test_preferences)) if test_preferences
                       else f"held-out {100 * test_fraction:.0f} %", command, diagnosis,
                       "```json\n" + json.dumps(history, indent=1) + "\n```")
    model.save(out, card)
    return RewardResult(accuracy, len(test), model.meta["best_epoch"], source,
                        found)


def _score_frames_file(model: RewardModel, path: Path) -> dict[str, Any]:
    """A single parquet file of frames (``observation.state``, ``action``, optional
    ``episode_index``), e.g. one exported trajectory or a pool's data file."""
    from enquery.datasets.arrow import column_matrix, read_table

    table = read_table(path, ("observation.state", "action"))

    obs, act = column_matrix(table, "observation.state"), column_matrix(table, "action")
    if obs.shape[1] != model.obs_dim:
        raise InvalidInputError(f"{path}: observations of size {obs.shape[1]}; the reward model "
                         f"expects {model.obs_dim}")
    episode = (table.column("episode_index").to_numpy() if "episode_index" in table.column_names
               else np.zeros(len(obs), dtype=np.int64))
    rewards = model.rewards(obs, act)
    episodes = [{"episode": int(e), "return": model.return_of(rewards[episode == e]),
                 "rewards": rewards[episode == e].round(5).tolist()} for e in np.unique(episode)]
    return {"trajectories": str(path), "episodes": episodes}


def run_score(model_dir: Path, trajectories: str) -> dict[str, Any]:
    """Score a pool (DATASET or DATASET@vNNNN) or a single parquet file of frames."""
    model = RewardModel.load(model_dir)
    if trajectories.endswith(".parquet"):
        return {"reward_model": str(model_dir), **_score_frames_file(model, Path(trajectories))}
    path, version = _ref(trajectories)
    pool, v = read_pool(path, version)
    obs_dim = pool[0].observations.shape[1]
    if obs_dim != model.obs_dim:
        raise InvalidInputError(f"{v.path}: observations of size {obs_dim}; the reward model in "
                         f"{model_dir} expects {model.obs_dim}")
    episodes = []
    for i, t in enumerate(pool):
        r = model.score(t)
        episodes.append({"episode": i, "return": model.trajectory_return(t),
                         "rewards": r.round(5).tolist()})
    return {"reward_model": str(model_dir), "pool": str(path), "version": v.name,
            "episodes": episodes}
