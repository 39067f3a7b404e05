"""Where aligned policies time out, and what r* says about it: a pilot's shipped policies on
fresh scenes (planar lidar), and for every timeout the robot's motion over its last 200 steps
with the learned term, the env's reward and r* there (the run's reward model rebuilt from the
pilot's labels, its normalisation and step cost from pi_raw's buffer, as the alignment does).

    python cards/experiments/preference_panel/timeout_states.py runs/PILOT pass-left:1 ...

Question: do the policies linger because r* pays for it (a reward to fix), or although r*
charges for it (the critics' extrapolation to states RAW's buffer never held)?
"""
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from enquery.agents.policy_io import load_policy
from enquery.agents.threads import torch_threads
from enquery.align.relabel import learned_term
from enquery.configuration import from_dict
from enquery.datasets.replay_buffer import load_transitions
from enquery.envs.batch import NavBatch
from enquery.evaluate.runner import evaluate_policy
from enquery.experiments.panel_config import QUERIES, PanelConfig
from enquery.experiments.preference_panel import draw, label_pairs
from enquery.reward.train import train_reward_model

SEED, EPISODES, TAIL = 1003, 400, 200
pilot, wanted = Path(sys.argv[1]), [a.split(":") for a in sys.argv[2:]]
stored = json.loads((pilot / "config.json").read_text())
cfg = from_dict(PanelConfig, stored.get("panel", stored))
buffer = load_transitions("datasets/pi_raw_replay_buffer")
out: dict = {}
with torch_threads(2):
    nav = NavBatch(load_policy(Path("cards/pi_raw")).env_config, lidar="planar")
    for teacher, r_text in wanted:
        r = int(r_text)
        pairs = label_pairs(Path("datasets/enq_queries"), teacher, cfg.seed)
        rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index("EnQ")])
        model = train_reward_model([pairs[i] for i in draw(pairs, cfg, rng)],
                                   replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
        term, scorer = learned_term(model, buffer.observation, buffer.action,
                                    cfg.align.normalisation, cfg.align.step_cost_quantile,
                                    failure_value=cfg.align.failure_value)
        pol = load_policy(pilot / "policies" / f"{teacher}_EnQ_r{r}")
        res, trajectories = evaluate_policy(pol.act, pol.env_config, SEED, EPISODES, batch=nav)
        rows = []
        for t in trajectories:
            if t.outcome != "timeout":
                continue
            learned = scorer.per_step(t.observations[:-1], t.actions)[-TAIL:]
            task = np.asarray(t.rewards[-TAIL:])
            rows.append({"moved_last": float(np.linalg.norm(np.ptp(t.poses[-TAIL:, :2], axis=0))),
                         "human_distance_last": float(np.mean(t.human_distance[-TAIL:])),
                         "goal_distance_end": float(t.goal_distance[-1]),
                         "learned": float(learned.mean()), "task": float(task.mean()),
                         "r_star": float((cfg.align.lam * learned
                                          + (1 - cfg.align.lam) * task).mean())})
        key = f"{teacher}_EnQ_r{r}"
        out[key] = {"success_rate": res.success_rate, "timeout_rate": res.timeout_rate,
                    "buffer_learned_quantiles": np.quantile(term, [0.5, 0.9, 0.99, 1.0]).tolist(),
                    "timeouts": rows}
        frozen = sum(x["moved_last"] < 0.05 for x in rows)
        print(f"{key}: SR {res.success_rate:.3f}, {len(rows)} timeouts ({frozen} standing still "
              f"over their last {TAIL} steps); r* over those steps: "
              f"{np.mean([x['r_star'] for x in rows]) if rows else float('nan'):+.2f} per step "
              f"(the learned term {np.mean([x['learned'] for x in rows]) if rows else float('nan'):+.2f}, "
              f"the env's {np.mean([x['task'] for x in rows]) if rows else float('nan'):+.2f})", flush=True)
    nav.close()
Path(f"runs/timeout_states_{pilot.name}.json").write_text(json.dumps(out, indent=1))
