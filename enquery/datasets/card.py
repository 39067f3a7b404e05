"""Dataset cards: README.md with Hugging Face YAML front matter beside each versioned dataset."""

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


def write_dataset_card(root: Path, title: str = "") -> Path:
    root = Path(root)
    latest = open_version(root)
    kind = latest.manifest["kind"]
    main = MAIN_FILE.get(kind, "")
    front = ["---", "license: mit", "tags:", "  - enquery", "  - robot-navigation",
             f"  - {kind}", "configs:", "  - config_name: default",
             f"    data_files: versions/{latest.name}/{main}", "---", ""]
    lines = [f"# {title or root.name}", "", DESCRIPTION.get(kind, ""), "",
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
