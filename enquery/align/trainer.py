"""Batch TD3 updates on relabelled buffers, many alignment runs at once.

Each run starts from all of pi_raw's weights (actor, critics, targets) and takes plain TD3
updates (GMDR off) on its own reward column; K runs share one stacked network
(:class:`EnsembleTD3` with kappa = 0, whose update equals SB3's ``TD3.train``, tested). After
every epoch each run is validated; each keeps the epoch its rule chooses (by default the most
aligned epoch that keeps the SR floor and, with ``confirm_episodes``, keeps it again on fresh
scenes; RAW's weights when none does).
"""

from __future__ import annotations

import time
from contextlib import closing
from typing import Any

import numpy as np
import torch

from enquery.agents.ensemble.batched_nets import StateDict
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import LoadedPolicy
from enquery.agents.threads import torch_threads
from enquery.align.choice import (
    RAW_EPOCH,
    AlignedRun,
    aligned_score,
    choose_epoch,
    improves,
    is_safe,
    learned_gain,
    most_aligned,
)
from enquery.align.confirm import confirm_runs
from enquery.align.online import Collector, GrowingBuffer, collect_schedule
from enquery.align.relabel import RelabelledBuffer
from enquery.configs.align import AlignConfig
from enquery.envs.batch import NavBatch
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy, evaluate_stacked
from enquery.progress import ReportingBar
from enquery.reward.improvement import improvement


def align_policies(raw: LoadedPolicy, buffer: RelabelledBuffer, cfg: AlignConfig,
                   progress: bool = True, desc: str = "align", position: int = 0
                   ) -> tuple[list[AlignedRun], float]:
    """Align ``buffer.runs`` copies of ``raw``, one per reward column; returns runs and wall s."""
    # One batch (and, with pybullet, one set of rooms) for every validation rollout of the call.
    with torch_threads(cfg.threads), closing(NavBatch(raw.env_config, lidar=cfg.val_lidar)) as nav:
        return _align(raw, buffer, cfg, nav, progress, desc, position)


def _align(raw: LoadedPolicy, buffer: RelabelledBuffer, cfg: AlignConfig, nav: NavBatch,
           progress: bool, desc: str, position: int = 0) -> tuple[list[AlignedRun], float]:
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([cfg.seed, 0xA11])
    env_cfg, td3 = raw.env_config, raw.td3_config
    k = buffer.runs
    ens = EnsembleTD3(k, env_cfg.obs_dim, env_cfg.polar_dim, td3, GMDRConfig(kappa=0.0),
                      env_cfg.distance_scale, bc_alpha=cfg.bc_alpha, precision=cfg.precision,
                      optimizer=cfg.optimizer, conservative=cfg.conservative_weight)
    ens.load_members([dict(raw.model.policy.state_dict())] * k)
    raw_success, raw_val = None, None
    if cfg.epoch_rule == "reward":  # the SR floor is relative to RAW on the same scenes
        raw_result, raw_val = evaluate_policy(raw.act, env_cfg, cfg.val_seed, cfg.val_episodes,
                                              batch=nav)
        raw_success = raw_result.success_rate

    def act(obs: np.ndarray) -> np.ndarray:
        return ens.act(torch.as_tensor(obs)).numpy()

    states: list[list[StateDict]] = [[] for _ in range(k)]
    history: list[list[dict[str, float]]] = [[] for _ in range(k)]
    t0 = time.perf_counter()
    # ``position`` > 0: one bar per process of a pool, each on its own line.
    bar = ReportingBar(total=cfg.epochs * cfg.updates_per_epoch, desc=desc,
                       disable=not progress, mininterval=2, unit="upd", position=position,
                       leave=position == 0)  # a pool worker's bar the pipeline's bar follows
    collector = _collector(buffer, cfg, env_cfg, td3.exploration_noise)
    source = collector.buffer if collector is not None else buffer
    schedule = collect_schedule(cfg.updates_per_epoch, cfg.online_steps)
    try:
        for epoch in range(1, cfg.epochs + 1):
            for u in range(cfg.updates_per_epoch):
                if collector is not None:
                    for _ in range(int(schedule[u])):
                        collector.step(act)
                ens.update(source.sample(rng, td3.batch_size))
                bar.update(1)
            bar.set_postfix_str(f"validating epoch {epoch} on {cfg.val_episodes} scenes")
            validation = evaluate_stacked(act, k, env_cfg, cfg.val_seed, cfg.val_episodes,
                                          batch=nav)
            for i, (result, trajectories) in enumerate(validation):
                history[i].append({"epoch": epoch, **_record(result, trajectories, buffer, i,
                                                             raw_val, cfg)})
                states[i].append({name: t.clone() for name, t in ens.member_state(i).items()})
            bar.set_postfix(val_sr=round(float(np.mean([h[-1]["success_rate"] for h in history])), 3))
        raw_state = {name: t.clone() for name, t in raw.model.policy.state_dict().items()}
        if cfg.blends:
            bar.set_postfix_str(f"validating {len(cfg.blends)} blends")
        blends = _validate_blends(act, ens, raw_state, states, history, buffer, cfg, nav, raw_val)
        runs = [_choose(history[i], states[i], blends[i], raw_state, raw_success, cfg)
                for i in range(k)]
        if cfg.confirm_episodes and cfg.epoch_rule == "reward":
            bar.set_postfix_str(f"confirming on {cfg.confirm_episodes} fresh scenes")
            runs = confirm_runs(raw, ens, act, runs, states, raw_state, cfg, nav)
    finally:
        bar.close()
        if collector is not None:
            collector.close()
    return runs, time.perf_counter() - t0


def _collector(buffer: RelabelledBuffer, cfg: AlignConfig, env_cfg: Any, noise: float
               ) -> Collector | None:
    """The runs' envs and growing buffer with ``cfg.online_steps`` (None: offline)."""
    if not cfg.online_steps:
        return None
    if len(buffer.scorers) != buffer.runs or len(buffer.lams) != buffer.runs:
        raise InvalidInputError("online alignment needs every run's reward model and lambda "
                                "(a buffer made by enquery.align.relabel.relabel)")
    grown = GrowingBuffer(buffer, cfg.epochs * cfg.online_steps)
    return Collector(env_cfg, grown, buffer.lams, noise, cfg.seed)


def _record(result: Any, trajectories: list[Any], buffer: RelabelledBuffer, i: int,
            raw_val: list[Any] | None, cfg: AlignConfig) -> dict[str, Any]:
    """Run i's validation record: SR, failure rates, min d_h, mean learned return and (with
    RAW's validation rollouts) its paired learned gain over RAW on the scenes both finish and
    P[better than RAW] under its reward's posterior (None: unknown)."""
    scorer = buffer.scorers[i] if buffer.scorers else None
    returns = [scorer(t) for t in trajectories] if scorer else [0.0] * len(trajectories)
    record: dict[str, Any] = {
        "success_rate": result.success_rate, "collision_rate": result.collision_rate,
        "timeout_rate": result.timeout_rate, "min_human_distance": result.min_human_distance,
        "learned_return": float(np.mean(returns)) if returns else 0.0}
    if raw_val is not None:  # with the "reward" rule, recorded whether or not it is a rule
        record["learned_gain"] = learned_gain(scorer, trajectories, returns, raw_val)
        found = improvement(scorer.model, trajectories, raw_val) if scorer else None
        record["improvement"] = None if found is None else found.probability
    return record


def _validate_blends(act: Any, ens: EnsembleTD3, raw_state: StateDict,
                     states: list[list[StateDict]],
                     history: list[list[dict[str, float]]], buffer: RelabelledBuffer,
                     cfg: AlignConfig, nav: NavBatch, raw_val: list[Any] | None
                     ) -> list[list[tuple[dict[str, float], StateDict]]]:
    """Per run, each blend of RAW with its most aligned epoch, and its validation record."""
    out: list[list[tuple[dict[str, float], StateDict]]] = [[] for _ in states]
    if not cfg.blends:
        return out
    best = [most_aligned(h, cfg.choice_measure) for h in history]
    for alpha in cfg.blends:
        mixed = [{n: raw_state[n] + alpha * (states[i][best[i]][n] - raw_state[n])
                  if raw_state[n].is_floating_point() else states[i][best[i]][n]
                  for n in raw_state} for i in range(len(states))]
        ens.load_members(mixed)
        validation = evaluate_stacked(act, len(states), nav.config, cfg.val_seed,
                                      cfg.val_episodes, batch=nav)
        for i, (result, trajectories) in enumerate(validation):
            out[i].append(({"epoch": best[i] + 1, "alpha": alpha,
                            **_record(result, trajectories, buffer, i, raw_val, cfg)}, mixed[i]))
    return out


def _choose(history: list[dict[str, float]], states: list[StateDict],
            blends: list[tuple[dict[str, float], StateDict]], raw_state: StateDict,
            raw_success: float | None, cfg: AlignConfig) -> AlignedRun:
    """What one run ships: the epoch (or blend) the rule chooses, else RAW."""
    level = cfg.improvement_level
    measure = cfg.choice_measure
    chosen = choose_epoch(history, cfg.epoch_rule, raw_success, cfg.sr_margin, level, measure)
    records = tuple(r for r, _ in blends)
    if cfg.epoch_rule == "reward" and blends:
        best_full = (aligned_score(history[chosen - 1], measure) if chosen != RAW_EPOCH
                     else -np.inf)
        ok = [(r, st) for r, st in blends if is_safe(r, raw_success, cfg.sr_margin)
              and improves(r, level) and aligned_score(r, measure) > best_full]
        if ok:
            record, state = max(ok, key=lambda rs: (aligned_score(rs[0], measure), rs[0]["alpha"]))
            return AlignedRun(state, int(record["epoch"]), history, raw_success,
                              alpha=record["alpha"], blends=records)
    if chosen == RAW_EPOCH:
        candidates = [*history, *records]
        safe = [h for h in candidates if is_safe(h, raw_success, cfg.sr_margin)]
        if safe:  # the improvement check stopped them
            best_p = max(float(h["improvement"]) for h in safe)
            reason = (f"no epoch that kept the validation SR floor was better than RAW with "
                      f"probability {level:g} under the reward model's posterior (best "
                      f"{best_p:.2f}): RAW's weights shipped")
        else:
            best_sr = max(h["success_rate"] for h in candidates)
            reason = (f"no epoch kept the validation SR within {100 * cfg.sr_margin:g} points of "
                      f"RAW's {raw_success:.2f} (best {best_sr:.2f}): RAW's weights shipped")
        return AlignedRun(raw_state, RAW_EPOCH, history, raw_success, reason, blends=records)
    return AlignedRun(states[chosen - 1], chosen, history, raw_success, blends=records)

