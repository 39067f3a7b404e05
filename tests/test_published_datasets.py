"""Every dataset in datasets/ verifies against its manifest and loads with `datasets` offline."""

import numpy as np
import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.cli import app
from enquery.datasets.pool import read_pool
from enquery.datasets.versions import open_version
from enquery.jobs.queries import SegmentQueryConfig, make_segment_queries
from enquery.queries.dataset import read_labels

PUBLISHED = sorted(p for p in paths.DATASETS.iterdir() if (p / "versions").is_dir()) \
    if paths.DATASETS.is_dir() else []


@pytest.mark.parametrize("root", PUBLISHED, ids=lambda p: p.name)
def test_published_dataset_verifies_and_loads(root):
    from datasets import Dataset

    result = CliRunner().invoke(app, ["datasets", "verify", str(root)])
    assert result.exit_code == 0, result.output
    version = open_version(root)
    main = {"trajectory-pool": "data/chunk-000/file-000.parquet", "query-pairs": "queries.parquet",
            "preference-labels": "labels.parquet", "replay-buffer": "replay_buffer.parquet"}
    ds = Dataset.from_parquet(str(version.file(main[version.manifest["kind"]])))
    assert ds.num_rows > 0
    assert (root / "README.md").read_text().startswith("---\n")


@pytest.mark.parametrize("method", ["enq", "bl"])
def test_published_labels_have_200_oracle_queries(method):
    prefs = read_labels(paths.DATASETS / f"{method}_labels_oracle")
    assert len(prefs.preferences) >= 200
    for a, b, p in prefs.pairs()[:50]:  # the oracle's rule holds on the published labels
        assert p == (0.5 if a.min_human_distance == b.min_human_distance
                     else float(a.min_human_distance > b.min_human_distance))


def test_pool_frames_equal_what_datasets_reads():
    from datasets import Dataset

    trajectories, version = read_pool(paths.DATASETS / "bl_pool")
    ds = Dataset.from_parquet(str(version.file("data/chunk-000/file-000.parquet")))
    first = trajectories[0]
    for t in range(len(first)):
        assert np.allclose(ds[t]["observation.state"], first.observations[t])
        assert np.allclose(ds[t]["action"], first.actions[t])


def test_same_seed_same_content_hash(tmp_path):
    hashes = []
    for run in ("a", "b"):
        pool, queries = make_segment_queries(paths.RAW_POLICY, SegmentQueryConfig(10, 20, 4, 7),
                                             tmp_path / run / "q", tmp_path / run / "p")
        hashes.append((pool.content_hash, queries.content_hash))
    assert hashes[0] == hashes[1]
