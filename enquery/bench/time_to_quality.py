"""Wall time to a good pi_raw: each training recipe until it reaches the bar, side by side.

    python -m enquery.bench.time_to_quality [--seeds 11,12,13] [--arms sb3,default]
        [--arm NAME:raw.robots=16,td3.batch_size=512,...] [--parallel 2] [--out runs/ttq]
    python -m enquery.bench.time_to_quality --summarise runs/ttq/time_to_quality.json

The bar (issue 55): validation SR >= 0.95 (the run's own evaluations: 50 scenes of seed 1000,
every ``eval_every`` steps) and then SR >= 0.95 on 100 held-out scenes (seed 1001), checked at
each evaluation that meets the first part; the run stops at the first that meets both. The
wall time is what the user waits for, ``train_raw`` from its call to its return (collection,
updates, validation evaluations, the buffer's file), less the held-out checks, which are the
benchmark's and are timed apart.

Arms: ``sb3`` is the reference, SB3's ``TD3.learn`` with the recipe that made the shipped
pi_raw before issue 55 (``SB3_REFERENCE``); ``default`` is what ``enquery train-raw`` runs;
``--arm`` adds a recipe by its overrides of ``TrainRawConfig`` (``raw.*``) and ``TD3Config``
(``td3.*``). Jobs run seed by seed, the arms of a seed at the same time (``--parallel``
processes of one thread each), so every ratio compares runs that shared the machine;
``--order arm`` runs an arm's seeds in a row instead, so the slow reference starts first and
each job has one beside it for longer (only the last jobs run alone). Seeds are validation
seeds: the reports use the scenes of seed 2026, which no arm sees here.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import platform
import statistics
import time
from pathlib import Path
from typing import Any

from enquery.configs.jobs import SB3_REFERENCE

BAR_SR = 0.95
HELD_OUT_SEED, HELD_OUT_EPISODES = 1001, 100
REFERENCE = "sb3"
# The reference: SB3's TD3.learn as it trained the shipped pi_raw (its steps and stop are the
# benchmark's, as for every arm).
NAMED_ARMS: dict[str, dict[str, Any]] = {
    REFERENCE: {f"raw.{k}": v for k, v in SB3_REFERENCE.items()
                if k not in ("steps", "stop_at_success", "stop_confirm_episodes")},
    "default": {},  # enquery train-raw's defaults
}


def parse_arm(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME:section.field=value,...`` -> (NAME, overrides), values typed by the field's default."""
    from enquery.configs.agents import TD3Config
    from enquery.configs.jobs import TrainRawConfig

    name, _, spec = text.partition(":")
    overrides: dict[str, Any] = {}
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        section, _, field = key.strip().partition(".")
        cls = {"raw": TrainRawConfig, "td3": TD3Config}.get(section)
        fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
        if field not in fields:
            raise SystemExit(f"--arm {text!r}: no field {key!r} (raw.* or td3.*)")
        default: Any = fields[field].default
        if isinstance(default, bool | str):
            overrides[key.strip()] = type(default)(value)
        elif isinstance(default, int):
            overrides[key.strip()] = int(float(value))
        else:  # float, or None (the actor's own rate)
            overrides[key.strip()] = float(value)
    return name, overrides


def _configs(overrides: dict[str, Any], seed: int, max_steps: int, eval_every: int) -> Any:
    from enquery.configs.agents import TD3Config
    from enquery.configs.jobs import TrainRawConfig

    raw = {k[4:]: v for k, v in overrides.items() if k.startswith("raw.")}
    td3 = {k[4:]: v for k, v in overrides.items() if k.startswith("td3.")}
    # The bar's second part is the benchmark's own held-out check (timed apart), not the
    # trainer's confirmation, which would look at other scenes first.
    raw = {"steps": max_steps, "eval_every": eval_every, **raw, "seed": seed, "threads": 1,
           "stop_at_success": BAR_SR, "stop_confirm_episodes": 0}
    return TrainRawConfig(**raw), TD3Config(**td3)


def run_arm(job: tuple[str, dict[str, Any], int, int, int, str]) -> dict[str, Any]:
    """One arm on one seed until the bar (or ``max_steps``): its figures."""
    name, overrides, seed, max_steps, eval_every, out = job
    from enquery.evaluate.runner import evaluate_policy
    from enquery.jobs.train_raw import train_raw, training_env

    cfg, td3 = _configs(overrides, seed, max_steps, eval_every)
    env = training_env(cfg)
    checks: list[dict[str, Any]] = []

    def held_out(steps: int, result: Any, policy: Any) -> bool:
        t0 = time.perf_counter()
        check, _ = evaluate_policy(policy, env, HELD_OUT_SEED, HELD_OUT_EPISODES)
        checks.append({"steps": steps, "validation_sr": result.success_rate,
                       "held_out_sr": check.success_rate,
                       "held_out_min_human_distance": round(check.min_human_distance, 4),
                       "check_s": time.perf_counter() - t0})
        return check.success_rate >= BAR_SR

    folder = Path(out) / f"{name}_s{seed}"
    t0 = time.perf_counter()
    policy = train_raw(folder, cfg, env, td3, overwrite=True, should_stop=held_out)
    wall = time.perf_counter() - t0 - sum(c["check_s"] for c in checks)
    meta = json.loads((policy / "config.json").read_text())["meta"]["run"]
    reached = bool(checks) and checks[-1]["held_out_sr"] >= BAR_SR
    return {"arm": name, "seed": seed, "overrides": overrides, "reached": reached,
            "wall_s": round(wall, 1), "env_steps": meta.get("stopped_at", cfg.steps),
            "updates": meta.get("updates"), "checks": checks, "folder": str(folder)}


def _cpu_kind() -> str:
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").is_file() else ""
    bf16 = "amx_bf16" in flags or "avx512_bf16" in flags
    return f"{platform.processor() or platform.machine()}, {mp.cpu_count()} cores, " + (
        "bf16 in hardware" if bf16 else "no bf16 hardware (AVX2)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="11,12,13")
    parser.add_argument("--arms", default=f"{REFERENCE},default")
    parser.add_argument("--arm", action="append", default=[], help="NAME:raw.x=..,td3.y=..")
    parser.add_argument("--max-steps", type=int, default=120_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--order", choices=("seed", "arm"), default="seed",
                        help="seed: the arms of a seed together; arm: an arm's seeds in a row "
                             "(the slow reference starts first and the pool stays full longer)")
    parser.add_argument("--out", default="runs/time_to_quality")
    parser.add_argument("--summarise", metavar="JSON", help="reprint a recorded run's figures")
    args = parser.parse_args()
    if args.summarise:
        results = json.loads(Path(args.summarise).read_text())["results"]
        print("\n".join(summarise(results)["lines"]))
        plot(results, Path(args.summarise).with_suffix(".png"))
        return
    arms = {a: NAMED_ARMS[a] for a in filter(None, args.arms.split(","))}
    arms.update(parse_arm(a) for a in args.arm)
    seeds = [int(s) for s in args.seeds.split(",")]
    jobs = [(a, o, s, args.max_steps, args.eval_every, args.out) for s in seeds
            for a, o in arms.items()]
    if args.order == "arm":
        jobs.sort(key=lambda job: list(arms).index(job[0]))  # stable: seeds stay in order
    print(f"time to quality: {len(arms)} arms x {len(seeds)} seeds on {_cpu_kind()}; bar: "
          f"validation SR >= {BAR_SR}, then >= {BAR_SR} on {HELD_OUT_EPISODES} scenes of seed "
          f"{HELD_OUT_SEED}; at most {args.max_steps} env steps", flush=True)
    with mp.get_context("spawn").Pool(args.parallel, maxtasksperchild=1) as pool:
        results = []
        for r in pool.imap(run_arm, jobs):
            results.append(r)
            print(f"  {r['arm']:>12} seed {r['seed']}: {'bar met' if r['reached'] else 'NOT met'}"
                  f" in {r['wall_s']:.0f} s, {r['env_steps']} env steps, {r['updates']} updates",
                  flush=True)
    summary = summarise(results)
    for line in summary["lines"]:
        print(line)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    record = {"machine": _cpu_kind(), "date": time.strftime("%Y-%m-%d"), "bar_sr": BAR_SR,
              "max_steps": args.max_steps, "results": results, "ratios": summary["ratios"],
              "wall_per_success": summary["wall_per_success"]}
    (Path(args.out) / "time_to_quality.json").write_text(json.dumps(record, indent=1))
    plot(results, Path(args.out) / "time_to_quality.png")


def plot(results: list[dict[str, Any]], path: Path) -> None:
    """Validation SR against wall time, one line per run (from its folder's learning curve),
    one colour per arm; a dot where the run met the bar."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arms = list(dict.fromkeys(r["arm"] for r in results))
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in results:
        curve = Path(r["folder"]) / "learning_curve.csv"
        if not curve.is_file():
            continue
        rows = list(csv.DictReader(curve.open()))
        wall = [float(x["wall_s"]) / 60 for x in rows]
        sr = [float(x["success_rate"]) for x in rows]
        colour = f"C{arms.index(r['arm'])}"
        ax.plot(wall, sr, color=colour, alpha=0.8,
                label=r["arm"] if r is next(x for x in results if x["arm"] == r["arm"]) else None)
        if r["reached"]:
            ax.plot(wall[-1], sr[-1], "o", color=colour)
    ax.axhline(BAR_SR, color="grey", ls=":", lw=1)
    ax.set(xlabel="wall time [min] (validation evaluations included)",
           ylabel="validation success rate", title="time to a good pi_raw (dot: bar met)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per arm: runs that met the bar, median wall, the median over the seeds where both met
    it of the reference's wall over the arm's (a missed bar has no time to compare), and the
    wall per policy that meets the bar: all the arm's wall, missed runs counted in full up to
    the step cap, over its runs that met it (what a user pays who restarts with a new seed
    when a run misses; it depends on the cap)."""
    by_seed = {(r["arm"], r["seed"]): r for r in results}
    ref = {s: r for (a, s), r in by_seed.items() if a == REFERENCE}
    lines, ratios, per_success = [], {}, {}
    for arm in dict.fromkeys(r["arm"] for r in results):
        runs = [r for r in results if r["arm"] == arm]
        met = sum(r["reached"] for r in runs)
        line = (f"{arm:>12}: bar met {met}/{len(runs)}, median wall "
                f"{statistics.median(r['wall_s'] for r in runs):.0f} s")
        pairs = [ref[r["seed"]]["wall_s"] / r["wall_s"] for r in runs
                 if r["reached"] and r["seed"] in ref and ref[r["seed"]]["reached"]]
        if arm != REFERENCE and pairs:
            ratios[arm] = round(statistics.median(pairs), 2)
            line += (f", {REFERENCE} / {arm} {ratios[arm]:.2f}x (median over the {len(pairs)} "
                     "seeds where both met the bar)")
        elif arm != REFERENCE:
            line += ", no seed where both met the bar"
        if met:
            per_success[arm] = round(sum(r["wall_s"] for r in runs) / met, 1)
            line += f"; wall per policy that meets the bar {per_success[arm]:.0f} s"
        lines.append(line)
    if REFERENCE in per_success:
        for arm, wall in per_success.items():
            if arm != REFERENCE:
                lines.append(f"{'':>12}  {REFERENCE} / {arm}, wall per policy that meets the bar: "
                             f"{per_success[REFERENCE] / wall:.2f}x")
    return {"lines": lines, "ratios": ratios, "wall_per_success": per_success}


if __name__ == "__main__":
    main()
