"""The align job: relabel pi_raw's buffer with K reward models, align K runs, evaluate, save."""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.agents.ensemble.ensemble_td3 import resolve_precision
from enquery.agents.policy_io import POLICY_KIND, LoadedPolicy, load_policy, save_policy
from enquery.agents.threads import resolve_threads
from enquery.align.choice import RAW_EPOCH, AlignedRun, best_over_lambdas, chosen_score
from enquery.align.relabel import check_compatible, relabel
from enquery.align.trainer import AlignConfig, align_policies
from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import check_target
from enquery.configs.jobs import AlignJob
from enquery.datasets.replay_buffer import load_transitions
from enquery.errors import InvalidInputError
from enquery.evaluate.config import EvaluateConfig
from enquery.evaluate.metrics import EvaluationResult
from enquery.evaluate.preference import Judge, predicted_win_probability, win_rate
from enquery.evaluate.runner import evaluate_policy
from enquery.hashing import artefact_hash, file_sha256
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory

CRASH_CHARGE = ("; each collision in the buffer charged lambda x the buffer's mean learned term "
                "/ (1 - gamma), and a collided validation rollout that mean for each step it cut "
                "short (`failure_value` \"mean\")")


def _interaction(cfg: dict[str, Any]) -> str:
    steps = int(cfg.get("online_steps") or 0)
    if not steps:
        return "without new environment interaction"
    return (f"with new experience ({steps} steps per epoch driven in its own env with TD3's "
            "exploration noise, stored with the same r* beside the buffer)")


def aligned_card(meta: dict[str, Any], evaluation: dict[str, Any] | None, command: str) -> str:
    """The aligned policy's model card: lineage, the alignment, its epoch table and evaluation."""
    cfg = meta["align"]
    checked = cfg.get("improvement_level") is not None
    shown = any("improvement" in h for h in meta["history"])
    gains = any("learned_gain" in h for h in meta["history"])
    history = "\n".join(f"| {h['epoch']} | {h['success_rate']:.2f} | {h['collision_rate']:.2f} | "
                        f"{h['timeout_rate']:.2f} | {h['min_human_distance']:.2f} | "
                        f"{h.get('learned_return', float('nan')):.1f} |"
                        + (f" {_number(h.get('learned_gain'))} |" if gains else "")
                        + (f" {_probability(h.get('improvement'))} |" if shown else "")
                        for h in meta["history"])
    cost = cfg.get("step_cost_quantile")
    learned = (f"(R_hat - c), c the {cost:g}-quantile of R_hat over the buffer (a per-step cost)"
               if cost is not None else "R_hat(s, a)")
    update = (f"TD3+BC updates (alpha {cfg['bc_alpha']:g})" if cfg.get("bc_alpha", 0) > 0
              else "TD3 updates")
    rule = _rule_text(cfg, checked)
    lam = meta["lam_used"] if meta.get("lam_used") is not None else cfg["lam"]
    choices = cfg.get("lam_choices") or ()
    chosen_lam = (f" (lambda chosen per reward model among {sorted([cfg['lam'], *choices])} like "
                  "the epoch, below)" if choices else "")
    sections = {
        "Alignment": (
            f"pi_raw ({meta['raw_policy']}) aligned {_interaction(cfg)}: its "
            f"replay buffer {meta['buffer']} relabelled with r* = {lam:g} * {learned} + "
            f"(1 - {lam:g}) * r{chosen_lam}, R_hat (re-normalised over the buffer) from "
            f"{meta['reward_model']}, then {cfg['epochs']} epochs of {cfg['updates_per_epoch']} "
            f"{update} from all of pi_raw's weights"
            + (CRASH_CHARGE if cfg.get("failure_value") == "mean" else "")
            + f". Chosen epoch: **{meta['best_epoch']}** "
            f"({rule})" + (f", blended with RAW's weights at alpha = **{meta['alpha']:g}**: RAW + "
                           "alpha (epoch - RAW), the most aligned blend that kept the SR floor"
                           if meta.get("alpha", 1.0) < 1.0 else "")
            + ".\n\n" + _confirmation_text(meta.get("confirmation"))
            + _teacher_check_text(meta.get("teacher_check"))
            + (f"**RAW shipped.** {meta['shipped_raw']}.\n\n" if meta.get("shipped_raw") else "")
            + "| epoch | val SR | val CR | val TR | val min d_h [m] | learned return |"
            + (" learned gain over RAW |" if gains else "")
            + (" P[better than RAW] |" if shown else "") + "\n"
            + "| --- " * (6 + shown + gains) + "|\n" + history),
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
    trained_on = (meta.get("reward_model_meta") or {}).get("trained_on") or {}
    preferences = (f"{trained_on['dataset']}@{trained_on['version']}"
                   if {"dataset", "version"} <= set(trained_on) else None)
    lineage = {"base_model": meta["raw_policy"], "raw_policy_sha256": meta.get("raw_policy_sha256"),
               "reward_model": meta["reward_model"],
               "reward_model_sha256": meta.get("reward_model_sha256"),
               "preferences": preferences,
               "preferences_content_hash": trained_on.get("content_hash"),
               "participant": (meta.get("reward_model_meta") or {}).get("participant"),
               "replay_buffer": meta["buffer"], "buffer_sha256": meta.get("buffer_sha256")}
    return render_card(ModelCard(
        title=("RAW (not aligned): pi_raw's weights, unchanged" if meta.get("shipped_raw")
               else "EnQuery preference-aligned TD3 policy"),
        summary=(f"**Not aligned**: this folder holds pi_raw's weights, because {meta['shipped_raw']}."
                 if meta.get("shipped_raw") else
                 "pi_raw aligned to a learned Bradley-Terry reward by replay-buffer relabelling "
                 "(de Heuvel et al., RO-MAN 2024, section Policy Alignment)."
                 + (f" Labels: participant `{lineage['participant']}`'s." * bool(lineage['participant']))),
        tags=["td3", "aligned", "preference-alignment"], base_model=meta["raw_policy"],
        datasets=[meta["buffer"], *([preferences] if preferences else [])], metrics=metrics,
        command=command, hyperparameters={**cfg, "threads_used": meta.get("threads_used"),
                                          "wall_s": round(meta["wall_s"], 1)},
        lineage={k: v for k, v in lineage.items() if v is not None},
        usage=("```python\nfrom enquery.agents.policy_io import load_policy\n\n"
               "policy = load_policy(\"THIS_FOLDER\")   # policy.act(obs_batch) -> actions\n```\n\n"
               "```bash\nenquery evaluate THIS_FOLDER --teacher oracle   # SR, min d_h, win "
               "rate against pi_raw\n```"),
        sections=sections))


def _rule_text(cfg: dict[str, Any], checked: bool) -> str:
    """The card's sentence for the epoch rule of an alignment config."""
    if cfg.get("epoch_rule", "success") == "reward":
        measure = ("mean learned return" if cfg.get("choice_measure", "return") == "return" else
                   "mean learned gain over RAW (on the scenes both reach the goal)")
        return (f"highest {measure} on {cfg['val_episodes']} validation scenes of seed "
                f"{cfg['val_seed']} among the epochs whose validation SR is >= RAW's - "
                f"{100 * cfg.get('sr_margin', 0.03):g} points"
                + (f" and that the reward model's weight posterior makes better than RAW there "
                   f"with probability >= {cfg['improvement_level']:g}" if checked else "")
                + ", RAW's weights when none is; ties to the later epoch")
    return (f"best success rate on {cfg['val_episodes']} validation scenes of seed "
            f"{cfg['val_seed']}; ties to the later epoch")


def _probability(p: float | None) -> str:
    return "n/a (no posterior)" if p is None else f"{p:.2f}"


def _number(x: float | None) -> str:
    return "n/a (no scene both finish)" if x is None else f"{x:.1f}"


def _confirmation_text(record: dict[str, Any] | None) -> str:
    if not record:
        return ""
    verdict = "kept" if record["passed"] else "did **not** keep"
    bound = (f", a paired SR loss of {100 * record['loss']:.1f} points, at most "
             f"{100 * record['upper_bound']:.1f} at {100 * record['confidence']:g} % confidence"
             if "upper_bound" in record else "")
    earlier = "".join(f" Epoch {r['epoch']} was tried there first: SR {r['success_rate']:.3f}, "
                      "it did not keep the floor." for r in record.get("earlier", []))
    tried = f"epoch {record['epoch']}" if "epoch" in record else "the chosen weights"
    return (f"Confirmation on {record['episodes']} fresh scenes of seed {record['seed']} (no "
            f"choice saw them):{earlier} The SR of {tried} {record['success_rate']:.3f} against "
            f"RAW's {record['raw_success_rate']:.3f}{bound}; it {verdict} the floor.\n\n")


def _teacher_check_text(record: dict[str, Any] | None) -> str:
    if not record:
        return ""
    verdict = "passed" if record["passed"] else "did **not** pass"
    return (f"The teacher's check on {record['scenes']} fresh scenes of seed {record['seed']}: "
            f"preferred to RAW in {record['wins']} of {record['wins'] + record['losses']} decided "
            f"pairs ({record['equal']} equal, {record['abstained']} abstained), one-sided "
            f"binomial p = {record['p_value']:.3f} (at most {1 - record['confidence']:.2g} to "
            f"ship); it {verdict}.\n\n")


def _verdict_text(evaluation: dict[str, Any]) -> str:
    parts = [f"{name} {w['rate']:.2f} ({w['scenes']} scenes)"
             for name, w in evaluation.get("win_rates", {}).items() if w.get("rate") is not None]
    text = (" Win rate against RAW on the scenes both finish, by teacher: " + ", ".join(parts)
            + "." if parts else "")
    if evaluation.get("predicted_win") is not None:
        text += (f" P[this policy's trajectory > RAW's] under its reward model: "
                 f"{evaluation['predicted_win']:.2f}.")
    return text


def save_aligned(raw: LoadedPolicy, run: AlignedRun, out: Path, meta: dict[str, Any],
                 evaluation: dict[str, Any] | None, command: str) -> Path:
    """Save one alignment run's chosen weights as a policy checkpoint with its card and evaluation."""
    raw.model.policy.load_state_dict(run.state)
    meta = {**meta, "best_epoch": run.best_epoch, "alpha": run.alpha, "history": run.history,
            "blends": list(run.blends), "confirmation": run.confirmation, "lam_used": run.lam,
            "teacher_check": run.teacher_check,
            "evaluation": evaluation}
    extra = ({"evaluation.json": (json.dumps(evaluation, indent=2) + "\n").encode()}
             if evaluation is not None else None)
    return save_policy(raw.model, out, raw.env_config, raw.td3_config,
                       aligned_card(meta, evaluation, command), meta=meta, extra_files=extra)


def verdicts(judges: Mapping[str, Judge], model: RewardModel | None,
             trajectories: list[Trajectory], raw_trajectories: list[Trajectory]) -> dict[str, Any]:
    """Win rates against RAW (same scenes) under each judge and P[aligned > RAW] under
    ``model`` (None without one); every judge draws from its own seeded generator."""
    rates = {name: win_rate(judge, trajectories, raw_trajectories,
                            np.random.default_rng([0x3A1, k])).to_dict()
             for k, (name, judge) in enumerate(sorted(judges.items()))}
    predicted = (None if model is None else predicted_win_probability(
        model.trajectory_return, trajectories, raw_trajectories))
    return {"win_rates": rates, "predicted_win": predicted}


def evaluate_and_save(raw: LoadedPolicy, run: AlignedRun, out: Path, meta: dict[str, Any],
                      scenes: EvaluateConfig, command: str, judge: Any = None,
                      rollouts: tuple[EvaluationResult, list[Trajectory]] | None = None,
                      ) -> tuple[dict[str, Any], list[Trajectory]]:
    """Evaluate the run's chosen epoch on the reported ``scenes`` (or take its ``rollouts`` there)
    and save it with its card; returns the evaluation and the trajectories (for per-episode
    figures). ``judge`` maps the trajectories to extra evaluation fields (win rates)."""
    raw.model.policy.load_state_dict(run.state)
    result, trajectories = rollouts or evaluate_policy(
        raw.act, raw.env_config, scenes.seed, scenes.episodes, lidar=scenes.lidar)
    evaluation = {"seed": scenes.seed, **result.to_dict(),
                  **(judge(trajectories) if judge is not None else {})}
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
    shipped_raw: str | None = None  # why RAW's weights were shipped instead of an aligned epoch
    # The teachers' verdicts against RAW on the reported scenes (enquery.evaluate.preference):
    # judge name -> WinRate dict; and P[aligned > RAW] under the run's own reward model.
    win_rates: dict[str, Any] = field(default_factory=dict)
    predicted_win: float | None = None
    alpha: float = 1.0  # < 1: RAW's weights blended with the epoch's (AlignConfig.blends)
    chosen_learned_return: float | None = None  # validation learned return of what ships
    lam: float | None = None  # the lambda chosen (AlignConfig.lam_choices; None: its lam)
    # What ships, by the figure the rule ranks with (AlignConfig.choice_measure; None: RAW).
    chosen_score: float | None = None
    teacher_check: dict[str, Any] | None = None  # AlignedRun.teacher_check

    def to_dict(self) -> dict[str, Any]:
        """The result as a JSON-able dict."""
        return asdict(self)


def align_with_models(policy_dir: Path, buffer: str | Path,
                      models: list[tuple[str, RewardModel, str]], outs: list[Path],
                      cfg: AlignConfig, scenes: EvaluateConfig | None = None,
                      command: str = "", progress: bool = True,
                      judges: Mapping[str, Judge] | None = None,
                      teacher: Judge | None = None, position: int = 0) -> list[AlignResult]:
    """The align job for K reward models at once: relabel pi_raw's buffer with each model
    (``models``: name, model, where it came from), align K stacked runs, evaluate each chosen
    epoch on the reported ``scenes`` (default: ``EvaluateConfig()``, seed 2026) and save it to
    its folder in ``outs``. With
    ``judges`` (name -> teacher), each run's win rate against RAW on those scenes under every
    judge, and under its own reward model, is part of its result and card. ``teacher`` (the one
    that gave the labels) has the last word when ``cfg.teacher_check`` is on."""
    # Everything that can be wrong with the inputs is checked before the first update.
    scenes = scenes or EvaluateConfig()
    if cfg.val_seed == scenes.seed:
        raise InvalidInputError(f"validation seed {cfg.val_seed} equals the evaluation seed")
    if cfg.confirm_episodes and cfg.confirm_seed == scenes.seed:
        raise InvalidInputError(f"confirmation seed {cfg.confirm_seed} equals the evaluation seed")
    if len(models) != len(outs):
        raise InvalidInputError(f"{len(models)} reward models for {len(outs)} output folders")
    if cfg.teacher_check and cfg.teacher_seed == scenes.seed:
        raise InvalidInputError(f"teacher-check seed {cfg.teacher_seed} equals the "
                                "evaluation seed")
    if cfg.teacher_check and teacher is None:
        raise InvalidInputError("teacher_check needs the teacher that gave the labels (a "
                                "simulated or user teacher); set --align.teacher-check 0")
    raw = load_policy(policy_dir)
    arrays = load_transitions(buffer)  # resolved and hash-checked once
    file, label = Path(arrays.file or buffer), arrays.label
    obs_dim = arrays.obs_dim
    if raw.env_config.obs_dim != obs_dim:
        raise InvalidInputError(f"{file}: observations of size {obs_dim}, the policy in {policy_dir} "
                         f"expects {raw.env_config.obs_dim}")
    for _name, model, source in models:
        check_compatible(file, obs_dim, model, Path(source))
    gated = [evidence_block(model, cfg.evidence_gate) for _, model, _ in models]
    open_models = [m for (_, m, _), g in zip(models, gated, strict=True) if g is None]
    aligned, wall = _align_open(raw, arrays, open_models, cfg, progress, "align " + "+".join(
        n for (n, _, _), g in zip(models, gated, strict=True) if g is None), position)
    raw_state = {k: t.clone() for k, t in raw.model.policy.state_dict().items()}
    raw_rollouts = evaluate_policy(raw.act, raw.env_config, scenes.seed, scenes.episodes,
                                   lidar=scenes.lidar)
    raw_trajectories = raw_rollouts[1]
    it = iter(aligned)
    runs = [next(it) if g is None else AlignedRun(raw_state, RAW_EPOCH, [], None, g) for g in gated]
    if cfg.teacher_check and teacher is not None:
        runs = teacher_checks(raw, runs, raw_state, cfg, scenes.lidar, teacher)
    for (name, _, _), run in zip(models, runs, strict=True):
        if run.shipped_raw:
            warn(f"warning: {name}: {run.shipped_raw}")
    results = []
    # What was read, by content: the policy's and buffer's files, each reward model's weights.
    read = {"raw_policy_sha256": artefact_hash(policy_dir), "buffer_sha256": file_sha256(file)}
    for (name, model, source), run, out in zip(models, runs, outs, strict=True):
        meta = {"raw_policy": paths.shown(policy_dir), "buffer": label, "reward_model": source,
                "reward_model_sha256": model.content_hash(), **read,
                "reward_model_meta": model.meta, "align": cfg.to_dict(),
                "precision_used": resolve_precision(cfg.precision),
                "threads_used": resolve_threads(cfg.threads), "wall_s": wall,
                "shipped_raw": run.shipped_raw}
        evaluation, trajectories = evaluate_and_save(
            raw, run, out, meta, scenes, command,
            lambda ts, model=model: verdicts(judges or {}, model, ts, raw_trajectories),
            # RAW's weights roll out as RAW did on these scenes (deterministic): not again.
            raw_rollouts if run.best_epoch == RAW_EPOCH else None)
        results.append(AlignResult(
            name, run.best_epoch, run.history, evaluation,
            [round(t.min_human_distance, 4) for t in trajectories], [t.outcome for t in trajectories],
            round(wall, 1), run.shipped_raw, evaluation["win_rates"], evaluation["predicted_win"],
            run.alpha, None if (c := run.chosen()) is None else c["learned_return"], run.lam,
            None if c is None else chosen_score(run, cfg.choice_measure), run.teacher_check))
    return results


def teacher_checks(raw: LoadedPolicy, runs: list[AlignedRun], raw_state: dict[str, Any],
                   cfg: AlignConfig, lidar: str, teacher: Judge) -> list[AlignedRun]:
    """Each moving run's choice beside RAW on ``cfg.teacher_check`` fresh scenes, judged by
    ``teacher``; a run that fails ships RAW with the reason (the check is kept either way)."""
    from dataclasses import replace

    from enquery.align.teacher_check import check_with_teacher

    if not any(r.best_epoch != RAW_EPOCH for r in runs):
        return runs
    seed, n = cfg.teacher_seed, cfg.teacher_check
    raw.model.policy.load_state_dict(raw_state)
    raw_trajectories = evaluate_policy(raw.act, raw.env_config, seed, n, lidar=lidar)[1]
    out = []
    for k, run in enumerate(runs):
        if run.best_epoch == RAW_EPOCH:
            out.append(run)
            continue
        raw.model.policy.load_state_dict(run.state)
        trajectories = evaluate_policy(raw.act, raw.env_config, seed, n, lidar=lidar)[1]
        check = check_with_teacher(teacher, trajectories, raw_trajectories, seed,
                                   cfg.teacher_confidence, np.random.default_rng([seed, k]))
        record = check.to_dict()
        out.append(replace(run, teacher_check=record) if check.passed else
                   replace(run, state=raw_state, best_epoch=RAW_EPOCH, alpha=1.0,
                           shipped_raw=f"epoch {run.best_epoch}" + (
                               f" (blend {run.alpha:g})" if run.alpha < 1.0 else "")
                           + f" was chosen, but {check.reason()}",
                           teacher_check={**record, "epoch": run.best_epoch,
                                          "alpha": run.alpha}))
    raw.model.policy.load_state_dict(raw_state)
    return out


def _align_open(raw: LoadedPolicy, arrays: Any, models: list[RewardModel], cfg: AlignConfig,
                progress: bool, desc: str, position: int = 0) -> tuple[list[AlignedRun], float]:
    """One run per model, or with ``cfg.lam_choices`` one per model and lambda (all stacked),
    each model keeping its best candidate (:func:`best_over_lambdas`)."""
    if not models:
        return [], 0.0
    lams = (cfg.lam, *cfg.lam_choices)
    relabelled = relabel(arrays, [m for m in models for _ in lams],
                         [x for _ in models for x in lams], cfg.normalisation,
                         cfg.step_cost_quantile, cfg.failure_value, raw.td3_config.gamma)
    runs, wall = align_policies(raw, relabelled, cfg, progress=progress, desc=desc,
                                position=position)
    if not cfg.lam_choices:
        return runs, wall
    n = len(lams)
    return [best_over_lambdas(runs[i * n:(i + 1) * n], lams, cfg.choice_measure)
            for i in range(len(models))], wall


def evidence_block(model: RewardModel, gate: float | None) -> str | None:
    """Why ``model``'s labels are not enough to move the policy (None: they are)."""
    evidence = model.meta.get("evidence")
    if gate is None or not isinstance(evidence, dict) or evidence.get("p_value") is None:
        return None
    p = float(evidence["p_value"])
    if p <= gate:
        return None
    return (f"the labels show no preference the reward model can predict (cross-validated "
            f"permutation p = {p:.3f} > {gate:g} over {evidence.get('pairs', '?')} pairs): "
            "RAW's weights shipped")


def warn(message: str) -> None:
    """A line on the terminal for something the user must know (the card says it too),
    written above any progress bar rather than through it."""
    from tqdm import tqdm

    tqdm.write(message, file=sys.stderr)


def run_align(policy_dir: Path, buffer: str, reward_model_dir: Path, out: Path,
              job: AlignJob | None = None, command: str = "", progress: bool = True,
              overwrite: bool = False) -> AlignResult:
    """Align pi_raw with one reward model and save the aligned policy with its card (``enquery
    align``)."""
    job = job or AlignJob()
    check_target(out, POLICY_KIND, overwrite)
    model = RewardModel.load(reward_model_dir)
    return align_with_models(policy_dir, buffer, [("aligned", model, paths.shown(reward_model_dir))],
                             [out], job.align, job.evaluation, command, progress)[0]
