"""``enquery artefacts``: the shipped cards and datasets copied beside an install, from a
checkout or a source distribution, verified; unsafe archives refused."""

from __future__ import annotations

import io
import shutil
import tarfile
from pathlib import Path

import pytest

from enquery import paths
from enquery.errors import InvalidInputError
from enquery.jobs.artefacts import fetch_artefacts


def _sdist(tmp_path: Path, extra: tarfile.TarInfo | None = None) -> Path:
    tree = tmp_path / "enquery-0.1.0"
    shutil.copytree(paths.DATASETS / "enq_labels_oracle", tree / "datasets" / "enq_labels_oracle")
    shutil.copytree(paths.DATASETS / "enq_queries", tree / "datasets" / "enq_queries")
    shutil.copytree(paths.DATASETS / "enq_pool", tree / "datasets" / "enq_pool")
    shutil.copytree(paths.CARDS / "reward_enq_oracle", tree / "cards" / "reward_enq_oracle")
    out = tmp_path / "enquery-0.1.0.tar.gz"
    with tarfile.open(out, "w:gz") as archive:
        archive.add(tree, arcname=tree.name)
        if extra is not None:
            archive.addfile(extra, io.BytesIO(b"x" * extra.size) if extra.isfile() else None)
    return out


def test_artefacts_from_an_sdist_are_usable_through_enquery_home(tmp_path, monkeypatch):
    home = tmp_path / "home"
    verified = fetch_artefacts(_sdist(tmp_path), home)
    assert verified == ["enq_labels_oracle", "enq_pool", "enq_queries"]
    monkeypatch.setenv("ENQUERY_HOME", str(home))
    import enquery

    assert len(enquery.load_preferences("enq_labels_oracle@v0001")) == 200
    assert enquery.load_reward_model("reward_enq_oracle").obs_dim == 34


@pytest.mark.parametrize("kind", ["symlink", "climb"])
def test_an_unsafe_archive_is_refused_and_leaves_nothing(tmp_path, kind):
    if kind == "symlink":
        extra = tarfile.TarInfo("enquery-0.1.0/datasets/evil")
        extra.type, extra.linkname = tarfile.SYMTYPE, "/etc/passwd"
    else:
        extra = tarfile.TarInfo("enquery-0.1.0/cards/../../evil")
        extra.size = 1
    with pytest.raises(InvalidInputError, match=r"link or a device|outside the archive"):
        fetch_artefacts(_sdist(tmp_path, extra), tmp_path / "home")
    assert not (tmp_path / "home").exists() and not (tmp_path.parent / "evil").exists()
