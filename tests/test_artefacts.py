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


def test_an_archive_above_the_bounds_is_refused_before_unpacking(tmp_path, monkeypatch):
    """A tar bomb: the bound on what an archive unpacks (raisable by the variable) is checked
    on the members' sizes before anything is extracted."""
    archive = _sdist(tmp_path)
    monkeypatch.setenv("ENQUERY_LIMIT_ARCHIVE_BYTES", "1000")
    with pytest.raises(InvalidInputError, match="ENQUERY_LIMIT_ARCHIVE_BYTES"):
        fetch_artefacts(archive, tmp_path / "home")
    monkeypatch.setenv("ENQUERY_LIMIT_ARCHIVE_MEMBERS", "3")
    monkeypatch.delenv("ENQUERY_LIMIT_ARCHIVE_BYTES")
    with pytest.raises(InvalidInputError, match="ENQUERY_LIMIT_ARCHIVE_MEMBERS"):
        fetch_artefacts(archive, tmp_path / "home")
    assert not (tmp_path / "home").exists()


def test_a_truncated_archive_is_one_clear_error(tmp_path):
    archive = _sdist(tmp_path)
    data = archive.read_bytes()
    archive.write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidInputError, match="damaged or truncated"):
        fetch_artefacts(archive, tmp_path / "home")
    assert not (tmp_path / "home").exists()


def _checkout(tmp_path: Path) -> Path:
    checkout = tmp_path / "checkout"
    for name in ("enq_labels_oracle", "enq_queries", "enq_pool"):
        shutil.copytree(paths.DATASETS / name, checkout / "datasets" / name)
    shutil.copytree(paths.CARDS / "reward_enq_oracle", checkout / "cards" / "reward_enq_oracle")
    return checkout


@pytest.mark.parametrize("link", ["outside file", "loop"])
def test_a_link_in_a_checkout_is_refused_and_nothing_outside_is_copied(tmp_path, link):
    checkout = _checkout(tmp_path)
    secret = tmp_path / "secret.txt"
    secret.write_text("not an artefact")
    if link == "outside file":
        (checkout / "cards" / "notes.txt").symlink_to(secret)
    else:
        (checkout / "cards" / "loop").symlink_to(checkout / "cards")
    with pytest.raises(InvalidInputError, match="is a link or not a regular file"):
        fetch_artefacts(checkout, tmp_path / "home")
    assert not (tmp_path / "home").exists()


def test_a_target_inside_the_checkout_or_a_linked_target_is_refused(tmp_path):
    checkout = _checkout(tmp_path)
    with pytest.raises(InvalidInputError, match="inside --from"):
        fetch_artefacts(checkout, checkout / "cards" / "home")
    (tmp_path / "real").mkdir()
    (tmp_path / "home").symlink_to(tmp_path / "real")
    with pytest.raises(InvalidInputError, match="symbolic link"):
        fetch_artefacts(checkout, tmp_path / "home")
    assert fetch_artefacts(checkout, tmp_path / "fresh") == ["enq_labels_oracle", "enq_pool",
                                                              "enq_queries"]
