"""The record job: a rerun recording of a policy's, an ensemble's or a dataset's episodes."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from enquery.configs.jobs import RecordConfig, RecordJob  # noqa: F401
from enquery.datasets.replay_buffer import DatasetError
from enquery.datasets.versions import open_version, parse_ref
from enquery.fileio import check_output_file


def _kind(source: Path, version: str | None) -> str:
    config = source / "config.json"
    if config.is_file():
        try:
            found = json.loads(config.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{config}: not valid JSON ({type(exc).__name__})") from exc
        if not isinstance(found, dict):
            raise DatasetError(f"{config}: expected a JSON object")
        return str(found.get("kind", ""))
    if (source / "versions").is_dir():
        return str(open_version(source, version).manifest.get("kind", ""))
    raise DatasetError(f"{source}: neither a checkpoint folder (config.json) nor a versioned "
                       "dataset (versions/)")


def run_record(source: str, out: Path, episodes: int = 10, seed: int = 2026,
               reward_model: Path | None = None, streamplot: bool = False,
               spawn: bool = False, overwrite: bool = False,
               progress: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Write ``out`` (.rrd) from SOURCE = policy / ensemble folder or DATASET[@vNNNN]."""
    from enquery.datasets.pool import POOL_KIND, read_pool
    from enquery.queries.dataset import LABEL_KIND, QUERY_KIND
    from enquery.viz.recording import (
        log_flow_field,
        log_rollouts,
        recording,
        send_layout,
        send_source,
    )

    path, version = parse_ref(source)
    kind = _kind(path, version or None)
    check_output_file(out, "recording", overwrite, (path, *([reward_model] if reward_model else [])))
    score = None
    if reward_model is not None:
        from enquery.reward.model import RewardModel

        score = RewardModel.load(reward_model).score
    logged: list[str] = []  # the views: episodes, query pairs, scenes
    series: list[str] = []  # the trajectory roots whose reward and R_hat are plotted
    with recording(out, name=f"enquery:{path.name}", spawn=spawn) as rec:
        if kind in ("td3-policy", "td3-ensemble"):
            from enquery.agents.ensemble.io import load_ensemble
            from enquery.agents.policy_io import load_policy
            from enquery.envs.scene import evaluation_scenes
            from enquery.rollouts.rollout import rollout
            from enquery.viz.recording import log_policies_by_scene

            members = (load_ensemble(path)[0] if kind == "td3-ensemble" else [load_policy(path)])
            config = members[0].env_config
            from enquery.hashing import tree_hash

            send_source(rec, kind, name=path.name, path=str(path), content_hash=tree_hash(path),
                        seed=seed, episodes=episodes)
            scenes = evaluation_scenes(seed, episodes, config)
            if len(members) > 1:  # members side by side on each scene, one colour each
                names = [f"member_{m}" for m in range(len(members))]
                roots = log_policies_by_scene(
                    rec, {n: rollout(member.act, scenes, config)
                          for n, member in zip(names, members, strict=True)}, config)
                logged += roots
                series += [f"{r}/{n}" for r in roots for n in names]
            else:
                roots = log_rollouts(rec, rollout(members[0].act, scenes, config), config, score)
                logged += roots
                series += roots
            if streamplot:
                from enquery.explain.flow_field import flow_field

                progress("computing the stream plot's flow field (one rollout per grid cell)")
                field = flow_field(members[0].act, scenes[0], config)
                log_flow_field(rec, "streamplot", field, scenes[0], config)
                logged.append("streamplot")
        elif kind == POOL_KIND:
            pool, pool_version = read_pool(path, version or None)
            config = _pool_config(pool, pool_version.manifest)
            send_source(rec, kind, name=path.name, version=pool_version.name,
                        content_hash=pool_version.content_hash)
            roots = log_rollouts(rec, pool[:episodes], config, score)
            logged += roots
            series += roots
        elif kind in (QUERY_KIND, LABEL_KIND):
            roots = _log_pairs(rec, path, version, kind, episodes, score)
            logged += roots
            series += [f"{root}/{side}" for root in roots for side in ("a", "b")]
        else:
            raise DatasetError(f"{path}: cannot record a {kind!r}")
        views = [e for e in logged if e != "streamplot"]
        layout = send_layout(rec, views + (["streamplot"] if "streamplot" in logged else []),
                             series=series, scored=score is not None)
    return {"out": str(out), "kind": kind, "entities": logged, "views": layout}


def _log_pairs(rec: Any, path: Path, version: str | None, kind: str, episodes: int,
               score: Any) -> list[str]:
    """The first ``episodes`` pairs of a query or label dataset, each side by side with its
    label (labels only); the source's name, version and hash as a property. Their roots."""
    from enquery.queries.dataset import LABEL_KIND, read_labels, read_queries
    from enquery.viz.recording import log_query_pair, send_source

    labels = read_labels(path, version or None) if kind == LABEL_KIND else None
    queries = labels.queries if labels is not None else read_queries(path, version or None)
    preferences = labels.preferences if labels is not None else {}
    teacher = str(labels.version.manifest.get("teacher", "")) if labels else ""
    config = _pool_config(queries.pool, queries.pool_version.manifest)
    shown = labels.version if labels is not None else queries.version
    send_source(rec, kind, name=path.name, version=shown.name, content_hash=shown.content_hash,
                teacher=teacher)
    pairs = ([p for p in queries.pairs if p.query_id in preferences] if labels
             else list(queries.pairs))
    return [log_query_pair(rec, pair.query_id, queries.segment(pair.a), queries.segment(pair.b),
                           config, score, preference=preferences.get(pair.query_id),
                           teacher=teacher)
            for pair in pairs[:episodes]]


def _pool_config(pool: list[Any], manifest: dict[str, Any]) -> Any:
    from enquery.envs.config import EnvConfig

    if not pool:
        raise DatasetError("the dataset holds no trajectories")
    # Pools record the env config they were rolled out with; older pools (before it was
    # recorded) were rolled out with the defaults (observation size checked).
    try:
        config = EnvConfig.from_dict(manifest["env"]) if "env" in manifest else EnvConfig()
    except (TypeError, ValueError, KeyError) as exc:
        raise DatasetError(f"pool manifest: invalid env config ({exc})") from exc
    if pool[0].observations.shape[1] != config.obs_dim:
        raise DatasetError(f"observations of size {pool[0].observations.shape[1]}, expected "
                           f"{config.obs_dim}")
    return config
