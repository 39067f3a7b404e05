"""Dataset cards: README.md with Hugging Face front matter (written by ``huggingface_hub``) beside
each versioned dataset."""

from __future__ import annotations

import json
from pathlib import Path

from enquery.datasets.versions import open_version, version_names
from enquery.fileio import atomic_write

MAIN_FILE = {
    "trajectory-pool": "data/chunk-000/file-000.parquet",
    "query-pairs": "queries.parquet",
    "preference-labels": "labels.parquet",
}
DESCRIPTION = {
    "trajectory-pool": "Trajectories of the enquery social-navigation simulator in the LeRobot "
                       "v3.0 layout (meta/info.json, meta/stats.json, meta/tasks.parquet, "
                       "meta/episodes/..., data/chunk-000/file-000.parquet; no videos).",
    "query-pairs": "Query pairs: segments [start, stop) of two episodes of a trajectory pool "
                   "version named in the manifest.",
    "preference-labels": "Preference labels for a query dataset version named in the manifest: "
                         "preference 1 = segment A preferred, 0 = B, 0.5 = equal.",
}


COLUMNS = {
    "trajectory-pool": (
        ("observation.state", "float32[34]", "the policy's observation: goal distance / 10 m, goal "
         "bearing / pi, human distance / 10 m, human bearing / pi, 30 lidar bins / 6 m "
         "(names in meta/info.json)"),
        ("observation.pose", "float32[3]", "robot x, y [m] and heading [rad], world frame"),
        ("observation.human_distance", "float32", "centre distance to the human [m]"),
        ("observation.goal_distance", "float32", "distance to the goal [m]"),
        ("action", "float32[2]", "normalised (v, omega) in [-1, 1]: v = 0.25 (a0 + 1) m/s, "
         "omega = pi a1 rad/s"),
        ("next.reward", "float32", "the paper's sparse reward of the step"),
        ("next.done", "bool", "the episode ended with this step (success, collision, timeout)"),
        ("next.loop", "bool", "the step closed a loop (-2 penalty)"),
        ("timestamp", "float32", "seconds since the episode's start (5 fps)"),
        ("frame_index / episode_index / index / task_index", "int64", "LeRobot's indices"),
    ),
    "query-pairs": (
        ("query_id", "int64", "the query's id (labels refer to it)"),
        ("a_episode, a_start, a_stop", "int64", "segment A: frames [start, stop) of an episode of "
         "the pool version named in the manifest"),
        ("b_episode, b_start, b_stop", "int64", "segment B, the same way"),
    ),
    "preference-labels": (
        ("query_id", "int64", "the query of the query dataset version named in the manifest"),
        ("preference", "float64", "1 = A preferred, 0 = B preferred, 0.5 = equal"),
        ("teacher", "string", "who labelled it (a simulated teacher's name, or human)"),
    ),
}


def write_dataset_card(root: Path, title: str = "") -> Path:
    """(Re)write the dataset's README.md card: Hugging Face front matter, columns, versions, the
    latest manifest."""
    root = Path(root)
    latest = open_version(root)
    kind = latest.manifest["kind"]
    main = MAIN_FILE.get(kind, "")
    tags = ["enquery", "robot-navigation", kind, *(["LeRobot"] if kind == "trajectory-pool"
                                                   else ["preference-learning"])]
    from huggingface_hub import DatasetCardData

    data = DatasetCardData(license="mit", task_categories=["robotics", "reinforcement-learning"],
                           tags=tags, configs=[{"config_name": "default",
                                                "data_files": f"versions/{latest.name}/{main}"}],
                           enquery={"kind": kind, "version": latest.name,
                                    "content_hash": latest.content_hash})
    front = ["---", data.to_yaml().strip(), "---", ""]
    columns = ["", "## Columns", "", "| column | type | meaning |", "| --- | --- | --- |",
               *(f"| `{c}` | {t} | {d} |" for c, t, d in COLUMNS.get(kind, ()))]
    lines = [f"# {title or root.name}", "", DESCRIPTION.get(kind, ""), *columns, "",
             f"Latest version: `{latest.name}` (content hash `{latest.content_hash[:16]}`).", "",
             "| version | created | content hash | parent | command |",
             "| --- | --- | --- | --- | --- |"]
    for name in version_names(root):
        m = open_version(root, name).manifest
        lines.append(f"| {name} | {m['created']} | `{m['content_hash'][:12]}` | "
                     f"{m['parent'] or '-'} | `{m['command'] or '-'}` |")
    details = {k: v for k, v in latest.manifest.items() if k not in ("files",)}
    lines += ["", "## Latest manifest (without the file list)", "", "```json",
              json.dumps(details, indent=2, sort_keys=True), "```", "",
              "Read it with `enquery datasets show`, check it with `enquery datasets verify`, or "
              f"load `versions/{latest.name}/{main}` with `datasets.Dataset.from_parquet`.", ""]
    return atomic_write(root / "README.md", "\n".join(front + lines))
