"""The second look before shipping (``AlignConfig.confirm_episodes``): what each run chose is
rolled out again beside RAW on fresh scenes that no choice has seen, and ships only if its
paired SR loss there is within the floor. With ``confirm_fallbacks`` a run whose choice fails
tries its next most aligned eligible epochs in turn, on the same scenes, before RAW ships.

Why: choosing among epochs on one set of validation scenes favours the candidates that kept
the floor by luck. Fresh scenes give an unbiased look at the one candidate tried there.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from enquery.agents.ensemble.batched_nets import StateDict
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.policy_io import LoadedPolicy
from enquery.align.choice import RAW_EPOCH, AlignedRun, ranked_epochs
from enquery.envs.batch import NavBatch
from enquery.evaluate.metrics import success_loss
from enquery.evaluate.runner import evaluate_policy, evaluate_stacked

Candidate = tuple[int, float, StateDict]  # (epoch, blend alpha, weights)


def candidates(run: AlignedRun, states: list[StateDict], cfg: Any) -> list[Candidate]:
    """What one run may ship, in the order the confirmation tries it: its choice, then up to
    ``cfg.confirm_fallbacks`` further eligible epochs, most aligned first ([] if RAW ships)."""
    if run.best_epoch == RAW_EPOCH:
        return []
    first: Candidate = (run.best_epoch, run.alpha, run.state)
    ranked = ranked_epochs(run.history, run.raw_success_rate, cfg.sr_margin,
                           cfg.improvement_level, cfg.choice_measure)
    rest = [e for e in ranked if not (e == run.best_epoch and run.alpha == 1.0)]
    return [first, *[(e, 1.0, states[e - 1]) for e in rest[:cfg.confirm_fallbacks]]]


def confirm_runs(raw: LoadedPolicy, ens: EnsembleTD3, act: Any, runs: list[AlignedRun],
                 states: list[list[StateDict]], raw_state: StateDict, cfg: Any,
                 nav: NavBatch) -> list[AlignedRun]:
    """Each run's candidates against RAW on ``cfg.confirm_episodes`` scenes of
    ``cfg.confirm_seed``, one round per candidate rank (all runs stacked): the first whose
    upper confidence bound of paired SR loss is within ``cfg.sr_margin`` ships; RAW's weights
    when none is."""
    queues = [candidates(run, states[i], cfg) for i, run in enumerate(runs)]
    if not any(queues):
        return runs
    seed, n = cfg.confirm_seed, cfg.confirm_episodes
    raw_result, raw_trajectories = evaluate_policy(raw.act, raw.env_config, seed, n, batch=nav)
    tried: list[list[dict[str, Any]]] = [[] for _ in runs]
    for rank in range(max(len(q) for q in queues)):
        todo = [i for i, q in enumerate(queues)
                if rank < len(q) and not (tried[i] and tried[i][-1]["passed"])]
        if not todo:
            break
        ens.load_members([queues[i][rank][2] if i in todo else raw_state
                          for i in range(len(runs))])
        results = evaluate_stacked(act, len(runs), raw.env_config, seed, n, batch=nav)
        for i in todo:
            result, trajectories = results[i]
            loss = success_loss(trajectories, raw_trajectories, cfg.confirm_confidence)
            epoch, alpha, _ = queues[i][rank]
            tried[i].append({"seed": seed, "episodes": n, "epoch": epoch, "alpha": alpha,
                             "success_rate": result.success_rate,
                             "raw_success_rate": raw_result.success_rate,
                             "min_human_distance": result.min_human_distance,
                             **loss.to_dict(),
                             "passed": loss.upper_bound <= cfg.sr_margin + 1e-9})
    return [_outcome(run, queue, records, raw_state, cfg)
            for run, queue, records in zip(runs, queues, tried, strict=True)]


def _outcome(run: AlignedRun, queue: list[Candidate], records: list[dict[str, Any]],
             raw_state: StateDict, cfg: Any) -> AlignedRun:
    """What ships after the confirmation: the candidate that passed, else RAW with the reason.
    The confirmation record is the last candidate tried, with the earlier ones under
    ``"earlier"`` (only when fallbacks were tried)."""
    if not queue:
        return run
    last = {**records[-1], **({"earlier": records[:-1]} if len(records) > 1 else {})}
    if last["passed"]:
        epoch, alpha, state = queue[len(records) - 1]
        return replace(run, state=state, best_epoch=epoch, alpha=alpha, confirmation=last)
    what = ", then ".join(_candidate_name(r) for r in records)
    lost = ", ".join(f"{100 * r['upper_bound']:.1f}" for r in records)
    reason = (f"the chosen {what} kept the SR floor on the validation scenes but not on "
              f"{last['episodes']} fresh scenes of seed {last['seed']}: SR "
              f"{last['success_rate']:.3f} against RAW's {last['raw_success_rate']:.3f}, a "
              f"loss of up to {lost} points at {100 * last['confidence']:g} % confidence "
              f"(floor {100 * cfg.sr_margin:g}): RAW's weights shipped")
    return replace(run, state=raw_state, best_epoch=RAW_EPOCH, shipped_raw=reason, alpha=1.0,
                   confirmation=last)


def _candidate_name(record: dict[str, Any]) -> str:
    alpha = record["alpha"]
    return f"epoch {record['epoch']}" + (f" blended at alpha {alpha:g}" if alpha < 1 else "")
