"""Bad dataset input gives a clear error naming the file, a non-zero exit, and writes nothing."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from enquery.cli import app
from enquery.datasets.pool import write_pool
from enquery.envs import evaluation_scenes
from enquery.queries.dataset import read_queries, write_labels, write_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

runner = CliRunner()


@pytest.fixture
def made(tmp_path):
    pool = rollout(GoToGoalController(), evaluation_scenes(6, 3), max_steps=50)
    pool_v = write_pool(tmp_path / "pool", pool)
    queries = write_queries(tmp_path / "q", pool_v,
                            segment_queries(pool, 5, 20, np.random.default_rng(0)), method="bl")
    return tmp_path, pool_v, queries


def _label(tmp_path):
    out = tmp_path / "labels"
    result = runner.invoke(app, ["label", "--queries", str(tmp_path / "q"), "--out", str(out)])
    assert result.exit_code != 0
    assert not (out / "versions").exists() or not any((out / "versions").iterdir())
    return result.output


def test_truncated_parquet(made):
    tmp_path, pool_v, _ = made
    data = pool_v.file("data/chunk-000/file-000.parquet")
    data.write_bytes(data.read_bytes()[:200])
    assert "file-000.parquet: " in _label(tmp_path) and "truncated or replaced" in _label(tmp_path)


def test_manifest_hash_mismatch(made):
    tmp_path, pool_v, _ = made
    path = pool_v.path / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["content_hash"] = "0" * 64
    path.write_text(json.dumps(manifest))
    out = _label(tmp_path)
    assert "pool" in out and "content hash" in out and "manifest.json" in out
    bad = runner.invoke(app, ["datasets", "verify", str(tmp_path / "pool")])
    assert bad.exit_code == 1 and "content_hash does not match" in bad.output


def test_missing_info_json(made):
    tmp_path, pool_v, _ = made
    pool_v.file("meta/info.json").unlink()
    assert "meta/info.json: listed in the manifest but missing" in _label(tmp_path)


def test_query_referencing_a_missing_episode(made):
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.datasets.version_write import write_version
    from enquery.datasets.versions import version_names
    from enquery.queries.types import QueryPair, SegmentRef

    tmp_path, pool_v, queries = made
    bad = [QueryPair(0, SegmentRef(0, 0, 20), SegmentRef(99, 0, 20))]
    with pytest.raises(DatasetError, match="references episode 99"):
        write_queries(tmp_path / "q", pool_v, bad, method="bl")
    assert version_names(tmp_path / "q") == ["v0001"]  # nothing written
    # A query dataset made elsewhere with such a reference is refused when read.
    table = pq.read_table(queries.file("queries.parquet")).to_pydict()
    table["b_episode"][2] = 99

    def build(folder):
        pq.write_table(pa.table(table), folder / "queries.parquet")
        return {k: queries.manifest[k] for k in ("method", "queries", "pool")}

    write_version(tmp_path / "q", build, kind="query-pairs")
    out = _label(tmp_path)
    assert "queries.parquet: query 2 references episode 99" in out


def test_labels_for_another_pool_version(made):
    tmp_path, pool_v, _ = made
    qs = read_queries(tmp_path / "q")
    write_labels(tmp_path / "labels-ok", qs, {0: 1.0}, teacher="oracle")
    # Replace the pool version the queries were made on by other content under the same name.
    other = rollout(GoToGoalController(), evaluation_scenes(7, 3), max_steps=50)
    v2 = write_pool(tmp_path / "other", other)
    import shutil

    shutil.rmtree(pool_v.path)
    shutil.copytree(v2.path, pool_v.path)
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.queries.dataset import read_labels

    with pytest.raises(DatasetError, match=r"q/versions/v0001/manifest\.json: references pool"):
        read_labels(tmp_path / "labels-ok")
