import os
import signal
import subprocess
import sys
import time

import pytest

from enquery.datasets.replay_buffer import DatasetError
from enquery.datasets.version_write import write_version
from enquery.datasets.versions import open_version, verify_version, version_names


def _writer(text):
    def build(folder):
        (folder / "data").mkdir()
        (folder / "data" / "a.txt").write_text(text)
        (folder / "meta.json").write_text('{"n": 1}')
        return {"note": text}

    return build


def test_versions_are_immutable_and_chained(tmp_path):
    v1 = write_version(tmp_path, _writer("one"), kind="test", command="make one")
    v2 = write_version(tmp_path, _writer("two"), kind="test")
    assert (v1.name, v2.name) == ("v0001", "v0002")
    assert v2.manifest["parent"] == "v0001" and v1.manifest["parent"] is None
    assert open_version(tmp_path).name == "v0002"
    pinned = open_version(tmp_path, "v0001")
    assert pinned.file("data/a.txt").read_text() == "one"
    assert pinned.manifest["command"] == "make one" and pinned.manifest["note"] == "one"
    assert verify_version(pinned) == []


def test_same_content_same_hash(tmp_path):
    a = write_version(tmp_path / "a", _writer("same"), kind="test")
    b = write_version(tmp_path / "b", _writer("same"), kind="test")
    assert a.content_hash == b.content_hash
    assert write_version(tmp_path / "c", _writer("other"), kind="test").content_hash != a.content_hash


def test_tampering_is_reported(tmp_path):
    v = write_version(tmp_path, _writer("one"), kind="test")
    (v.path / "data" / "a.txt").write_text("two")  # same size, other content
    problems = verify_version(open_version(tmp_path, verify=False))
    assert len(problems) == 1 and "a.txt: content differs" in problems[0]
    with pytest.raises(DatasetError, match=r"a\.txt: content differs from the manifest's sha256"):
        open_version(tmp_path)  # a reader checks the hash before it decodes anything
    (v.path / "data" / "a.txt").write_text("longer content")
    with pytest.raises(DatasetError, match=r"a\.txt: 14 bytes, the manifest says 3"):
        open_version(tmp_path)
    with pytest.raises(DatasetError, match="no version 'v0009'"):
        open_version(tmp_path, "v0009")


def test_killed_write_leaves_previous_version_intact(tmp_path):
    write_version(tmp_path, _writer("good"), kind="test")
    script = f"""
import time
from pathlib import Path
from enquery.datasets.version_write import write_version
def build(folder):
    (folder / "part.bin").write_bytes(b"x" * 1000)
    print("writing", flush=True)
    time.sleep(30)
write_version(Path({str(tmp_path)!r}), build, kind="test")
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    time.sleep(0.1)
    assert version_names(tmp_path) == ["v0001"]
    latest = open_version(tmp_path)
    assert latest.name == "v0001" and latest.file("data/a.txt").read_text() == "good"
    assert verify_version(latest) == []
    # The next write goes on from v0001 and ignores the dead staging folder.
    assert write_version(tmp_path, _writer("next"), kind="test").name == "v0002"


def test_empty_version_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="empty version"):
        write_version(tmp_path, lambda folder: None, kind="test")
    assert version_names(tmp_path) == []


def test_datasets_cli(tmp_path):
    from typer.testing import CliRunner

    from enquery.cli import app

    write_version(tmp_path, _writer("one"), kind="test")
    runner = CliRunner()
    assert "v0001" in runner.invoke(app, ["datasets", "list", str(tmp_path)]).output
    assert '"kind": "test"' in runner.invoke(app, ["datasets", "show", str(tmp_path)]).output
    ok = runner.invoke(app, ["datasets", "verify", str(tmp_path)])
    assert ok.exit_code == 0 and "1 version(s) verified" in ok.output
    (tmp_path / "versions" / "v0001" / "meta.json").write_text('{"n": 2}')
    bad = runner.invoke(app, ["datasets", "verify", str(tmp_path)])
    assert bad.exit_code == 1 and "meta.json: content differs" in bad.output


def test_an_identical_rerun_adds_no_version(tmp_path):
    from enquery.datasets.version_write import write_version
    from enquery.datasets.versions import version_names

    def build(folder):
        (folder / "data.txt").write_text("same\n")

    first = write_version(tmp_path / "d", build, kind="toy")
    again = write_version(tmp_path / "d", build, kind="toy")
    assert again.name == first.name == "v0001" and version_names(tmp_path / "d") == ["v0001"]

    def other(folder):
        (folder / "data.txt").write_text("changed\n")

    assert write_version(tmp_path / "d", other, kind="toy").name == "v0002"
