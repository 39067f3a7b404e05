"""Every command refuses bad input of each class with exit code 2, one message naming the file
or argument, no traceback, and nothing written.

Classes: a missing path, a file or folder of the wrong kind, a binary config, a corrupt or
malformed dataset (a flipped bit, a manifest without ``files``, a labels table without its
``preference`` column, a preference outside {0, 0.5, 1}, a missing or malformed version), an
argument out of range (negative seed, huge episode counts, non-finite sizes, bad lists), an
output that cannot be written, a truncated training state.
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.cli import app
from enquery.datasets.pool import write_pool
from enquery.datasets.versions import MANIFEST, content_hash, open_version
from enquery.envs import evaluation_scenes
from enquery.queries.dataset import read_queries, write_labels, write_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

runner = CliRunner()


def _rehash(version_dir: Path) -> None:
    """Make a manifest vouch for files edited in place (a well-formed but wrong dataset)."""
    import hashlib

    manifest = json.loads((version_dir / MANIFEST).read_text())
    for rel, entry in manifest["files"].items():
        data = (version_dir / rel).read_bytes()
        entry.update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))
    manifest["content_hash"] = content_hash(manifest["files"])
    (version_dir / MANIFEST).write_text(json.dumps(manifest))


@pytest.fixture(scope="module")
def w(tmp_path_factory) -> dict[str, Path]:
    """The bad inputs, each a path (built once; commands must leave them as they are)."""
    root = tmp_path_factory.mktemp("bad-inputs")
    pool = rollout(GoToGoalController(), evaluation_scenes(6, 3), max_steps=50)
    pool_v = write_pool(root / "good" / "pool", pool)
    write_queries(root / "good" / "q", pool_v,
                  segment_queries(pool, 6, 20, np.random.default_rng(0)), method="bl")
    write_labels(root / "good" / "labels", read_queries(root / "good" / "q"),
                 {i: float(i % 2) for i in range(6)}, teacher="oracle")

    def labels_copy(name: str) -> Path:
        shutil.copytree(root / "good", root / name)
        return open_version(root / name / "labels").path

    v = labels_copy("flipped")
    data = bytearray((v / "labels.parquet").read_bytes())
    data[len(data) // 2] ^= 1
    (v / "labels.parquet").write_bytes(bytes(data))
    v = labels_copy("no-files")
    manifest = json.loads((v / MANIFEST).read_text())
    del manifest["files"]
    (v / MANIFEST).write_text(json.dumps(manifest))
    v = labels_copy("no-preference")
    pq.write_table(pa.table({"query_id": list(range(6)), "teacher": ["x"] * 6}),
                   v / "labels.parquet")
    _rehash(v)
    v = labels_copy("odd-preference")
    pq.write_table(pa.table({"query_id": list(range(6)), "preference": [0.3] * 6,
                             "teacher": ["x"] * 6}), v / "labels.parquet")
    _rehash(v)
    v = labels_copy("bad-latest")
    (root / "bad-latest" / "labels" / "LATEST").write_text("v0007\n")

    (root / "user").mkdir()
    (root / "user" / "notes.txt").write_text("my notes\n")
    (root / "binary").mkdir()
    (root / "binary" / "config.json").write_bytes(bytes(range(256)))
    (root / "binary" / "model.safetensors").write_bytes(b"\x00" * 64)
    (root / "file").write_bytes(b"\x89PNG not what it claims \xff\xfe")
    # a user's own files, beside and inside artefacts (issue 27: none may be written over)
    (root / "thesis.tex").write_text("\\documentclass{article}\n")
    (root / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    shutil.copytree(paths.RAW_POLICY, root / "policy")
    shutil.copytree(paths.CARDS / "reward_enq_oracle", root / "rm")
    (root / "rm" / "notes.txt").write_text("my notes on this model\n")
    big = root / "big-net"
    shutil.copytree(paths.RAW_POLICY, big)
    config = json.loads((big / "config.json").read_text())
    config["td3"]["net_arch"] = [1_000_000_000, 300]
    (big / "config.json").write_text(json.dumps(config))
    runner.invoke(app, ["score", str(paths.CARDS / "reward_enq_oracle"), str(root / "good" / "pool"),
                        "--json", str(root / "scores.json")])
    assert json.loads((root / "scores.json").read_text())["kind"] == "scores"
    v = labels_copy("latest-zero")
    (root / "latest-zero" / "labels" / "LATEST").unlink()
    (root / "latest-zero" / "labels" / "LATEST").symlink_to("/dev/zero")
    v = labels_copy("latest-secret")
    (root / "secret.txt").write_text("password=hunter2\n")
    (root / "latest-secret" / "labels" / "LATEST").unlink()
    (root / "latest-secret" / "labels" / "LATEST").symlink_to(root / "secret.txt")
    v = labels_copy("latest-huge")
    (root / "latest-huge" / "labels" / "LATEST").write_text("v" * 5_000_000)
    v = labels_copy("linked-data")
    (v / "labels.parquet").unlink()
    (v / "labels.parquet").symlink_to(root / "secret.txt")
    _rehash(v)
    v = labels_copy("escaping-ref")
    manifest = json.loads((v / MANIFEST).read_text())
    manifest["queries"]["path"] = "../../../../../../etc"
    (v / MANIFEST).write_text(json.dumps(manifest))
    return {"root": root, "missing": root / "missing", "user": root / "user",
            "binary": root / "binary", "file": root / "file", "good": root / "good",
            "thesis": root / "thesis.tex", "photo": root / "photo.png",
            "policy": root / "policy", "rm": root / "rm", "big_net": big,
            "scores": root / "scores.json",
            **{n.replace("-", "_"): root / n / "labels" for n in (
                "flipped", "no-files", "no-preference", "odd-preference", "bad-latest",
                "latest-zero", "latest-secret", "latest-huge", "linked-data", "escaping-ref")}}


RAW, REWARD, ENSEMBLE = "@raw", "@reward", "@ensemble"
SHIPPED = {RAW: lambda: paths.RAW_POLICY, REWARD: lambda: paths.CARDS / "reward_enq_oracle",
           ENSEMBLE: lambda: paths.ENSEMBLE}

# (command line with {placeholders}, text the message must contain). {out} must stay unwritten.
CASES = [
    # missing paths
    ("demo --policy {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("evaluate {missing}", "{missing}: not a checkpoint folder"),
    ("datasets list {missing}", "{missing}: does not exist"),
    ("datasets show {missing}", "{missing}: does not exist"),
    ("query segments --policy {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("query ensemble --ensemble {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("label --queries {missing} --out {out}", "{missing}: does not exist"),
    ("train-reward --preferences {missing} --out {out}", "{missing}: does not exist"),
    ("train-reward --preferences {good}/labels --test-preferences {missing} --out {out}",
     "{missing}: does not exist"),
    ("score {missing} {good}/pool", "{missing}: not a checkpoint folder"),
    ("score @reward {missing}", "{missing}: does not exist"),
    ("align --reward-model {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("align --reward-model @reward --buffer {missing} --out {out}", "{missing}"),
    ("train-ensemble --policy {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("streamplot {missing} --out {out}.png", "{missing}: not a checkpoint folder"),
    ("record {missing} --out {out}.rrd", "{missing}"),
    ("pipeline --preset tiny --preferences {missing} --out {out}", "{missing}"),
    ("query-efficiency --enq {missing} --out {out}", "{missing}: does not exist"),
    ("query active --ensemble {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("query active --queries.method bl --policy {missing} --out {out}", "{missing}: not a checkpoint folder"),
    # a file or folder of the wrong kind
    ("evaluate {user}", "{user}/config.json: missing"),
    ("datasets list {user}", "{user}: is not a versioned dataset"),
    ("label --queries {good}/labels --out {out}", "not a query dataset"),
    ("train-reward --preferences {good}/q --out {out}", "not a preference-label dataset"),
    ("score @reward {file}", "{file}"),
    ("record {user} --out {out}.rrd", "{user}"),
    ("label --queries {good}/q --labels.teacher nobody --out {out}", "unknown teacher 'nobody'"),
    ("align --reward-model @raw --out {out}", "expected 'reward-model'"),
    ("streamplot --scene {file} --out {out}.png", "{file}: not a valid scene"),
    # a binary config
    ("demo --policy {binary} --out {out}", "{binary}/config.json: not valid JSON"),
    ("evaluate {binary}", "{binary}/config.json: not valid JSON"),
    ("score {binary} {good}/pool", "{binary}/config.json: not valid JSON"),
    ("query ensemble --ensemble {binary} --out {out}", "{binary}/config.json: not valid JSON"),
    ("align --reward-model {binary} --out {out}", "{binary}/config.json: not valid JSON"),
    # corrupt or malformed datasets
    ("train-reward --preferences {flipped} --out {out}", "labels.parquet: content differs"),
    ("train-reward --preferences {no_files} --out {out}", "no 'files' table"),
    ("train-reward --preferences {no_preference} --out {out}", "missing columns ['preference']"),
    ("train-reward --preferences {odd_preference} --out {out}", "has preference 0.3"),
    ("train-reward --preferences {bad_latest} --out {out}", "names v0007"),
    ("train-reward --preferences {good}/labels@v0009 --out {out}", "no version 'v0009'"),
    ("train-reward --preferences {good}/labels@latest --out {out}", "not a version name"),
    ("record {flipped} --out {out}.rrd", "content differs"),
    ("datasets show {no_files}", "no 'files' table"),
    # arguments out of range
    ("evaluate @raw --evaluation.seed -1", "evaluation.seed"),
    ("evaluate @raw --evaluation.episodes 999999999999999999999", "evaluation.episodes"),
    ("streamplot --scene 2026:-1 --out {out}.png", "--scene '2026:-1'"),
    ("streamplot --streamplot.size inf --out {out}.png", "streamplot.size"),
    ("align --reward-model @reward --align.lam 2 --out {out}", "align.lam"),
    ("train-ensemble --ensemble.members 1 --out {out}", "ensemble.members"),
    ("train-ensemble --gmdr.kappa nan --out {out}", "gmdr.kappa"),
    ("ensemble-grid --kappas -1 --out {out}", "kappas must be finite numbers >= 0"),
    ("ensemble-grid --steps 0 --out {out}", "steps and val_episodes must be >= 1"),
    ("ensemble-grid --kappas abc --out {out}", "kappas: 'abc' is not a number"),
    ("query-efficiency --counts 0 --out {out}", "counts and repeats must be >= 1"),
    ("pipeline --preset nosuch --out {out}", "unknown preset 'nosuch'"),
    ("pipeline --preset tiny --align.lam abc --out {out}", "align.lam"),
    ("pipeline --preset tiny --align.nofield 1 --out {out}", "align.nofield"),
    ("alignment-table --out {out} --queries 999", "the table asks for N_Q = 999"),
    ("alignment-table --out {out} --repeats 0", "repeats"),
    ("query active --queries.active.select margin --out {out}", "select must be one of"),
    ("query active --queries.active.queries 2 --queries.active.rounds 5 --out {out}", "rounds <= queries"),
    ("query active --labels.teacher nobody --out {out}", "unknown teacher 'nobody'"),
    ("query active --queries.method nope --out {out}", "method must be one of"),
    ("active-queries --out {out} --selections foo", "selections must be some of"),
    ("active-queries --out {out} --counts 6,3", "counts must increase"),
    ("active-queries --out {out} --counts 100000 --show-config", "BL draws only bl_pairs"),
    ("active-queries --out {out} --align_cells enq-nope", "align cell 'enq-nope'"),
    # outputs that cannot be written
    ("train-raw --out {file}/run --raw.steps 64", "{file} is a file"),
    ("evaluate @raw --evaluation.episodes 1 --json {file}/m.json", "--json"),
    ("record @raw --record.episodes 1 --out {file}/x.rrd", "{file} is a file"),
    ("streamplot --out {file}/x.png", "{file} is a file"),
    ("train-reward --preferences {good}/labels --out {file}/rm", "{file} is a file"),
    ("query segments --bl.episodes 2 --out {file}/q", "{file} is a file"),
    ("query active --out {file}/q", "{file} is a file"),
    # issue 27: file outputs never replace a user's file, an input, or without --overwrite
    ("evaluate {policy} --evaluation.episodes 1 --json {policy}/config.json", "an input of this command"),
    ("score @reward {good}/pool --json {thesis}", "a file enquery did not write"),
    ("score @reward {good}/pool --json {scores}", "pass --overwrite"),
    ("score @reward {good}/pool --json {good}/pool/README.md", "an input of this command"),
    ("record @raw --record.episodes 1 --out {thesis}", "a file enquery did not write"),
    ("streamplot --streamplot.resolution 2 --out {photo}", "a file enquery did not write"),
    ("streamplot --streamplot.resolution 2 --out {scores}", "a 'scores' output"),
    ("train-reward --preferences {good}/labels --out {rm} --overwrite", "notes.txt, which "
     "enquery did not write"),
    # work sizes bounded, every setting checked before any work
    ("pipeline --preset tiny --align.epochs 1000000000000 --show-config", "align.epochs"),
    ("pipeline --preset tiny --align.epochs 1000000000000 --out {out}", "ENQUERY_LIMIT_EPOCHS"),
    ("query ensemble --enq.queries 100000000 --out {out}", "above the bound"),
    ("train-reward --preferences {good}/labels --reward.ensemble 1000000 --out {out}", "ensemble"),
    ("active-queries --counts 1000000 --out {out}", "above the bound"),
    ("train-raw --raw.threads 100000 --out {out}", "threads = 100000"),
    ("pipeline --preset tiny --labels.teacher nobody --out {out}", "unknown teacher 'nobody'"),
    ("pipeline --preset tiny --bl.segment_length 100000 --out {out}", "bl.segment_length"),
    ("evaluate {big_net} --evaluation.episodes 1", "{big_net}/config.json: invalid env or td3 section"),
    ("record {binary} --out {out}.rrd", "{binary}/config.json: not valid JSON"),
    ("alignment-table --out {out} --ray 127.0.0.1:1 --repeats 1", "--ray"),
    # LATEST a small regular file; no links in a version; references checked like readers do
    ("train-reward --preferences {latest_zero} --out {out}", "LATEST: not a regular file"),
    ("datasets list {latest_secret}", "LATEST: not a regular file"),
    ("train-reward --preferences {latest_huge} --out {out}", "LATEST: 5000000 bytes"),
    ("train-reward --preferences {linked_data} --out {out}", "is a symbolic link"),
    ("train-reward --preferences {escaping_ref} --out {out}", "cannot be opened"),
]


def _args(line: str, w: dict[str, Path], out: Path) -> list[str]:
    words = []
    for word in line.split():
        if word in SHIPPED:
            word = str(SHIPPED[word]())
        words.append(word.format(out=out, **w) if "{" in word else word)
    return words


def _flat(text: str) -> str:
    """Rich's error box unwrapped into one line of words."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize("line,expected", CASES, ids=[c[0].split(" --out")[0][:60] for c in CASES])
def test_bad_input_is_refused_clearly(w, tmp_path, line, expected):
    out = tmp_path / "out"
    before = _hashes(w["root"])
    result = runner.invoke(app, _args(line, w, out))
    text = _flat(result.output)
    assert result.exit_code == 2, text
    assert _flat(expected.format(out=out, **w)) in text, text
    assert "Traceback" not in result.output and "internal error" not in text
    assert "hunter2" not in text  # a linked secret is never echoed
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir()), "something was written"
    assert _hashes(w["root"]) == before, "a file of the user's changed"


def _hashes(root: Path) -> dict[str, str]:
    """Every file (and link) under ``root`` with the hash of its bytes (links: their target)."""
    import hashlib

    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_symlink():
            out[rel] = f"-> {p.readlink()}"
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_inputs_are_left_as_they_were(w):
    """Commands only read their inputs: the good datasets still verify."""
    for name in ("pool", "q", "labels"):
        result = runner.invoke(app, ["datasets", "verify", str(w["good"] / name)])
        assert result.exit_code == 0, result.output
    assert (w["user"] / "notes.txt").read_text() == "my notes\n"


def test_verify_names_every_problem(w):
    for name, problem in (("flipped", "content differs"), ("bad_latest", "names v0007"),
                          ("no_files", "no 'files' table")):
        result = runner.invoke(app, ["datasets", "verify", str(w[name])])
        assert result.exit_code == 1 and problem in _flat(result.output), result.output
    result = runner.invoke(app, ["datasets", "verify", str(w["user"])])
    assert result.exit_code == 1 and "holds no dataset versions" in result.output
    # what readers refuse, verify refuses too (one code path): links, escaping references
    for name, problem in (("linked_data", "is a symbolic link"), ("escaping_ref", "cannot be "
                          "opened"), ("latest_zero", "not a regular file"),
                          ("latest_huge", "5000000 bytes")):
        result = runner.invoke(app, ["datasets", "verify", str(w[name])])
        assert result.exit_code == 1 and problem in _flat(result.output), result.output
        assert "hunter2" not in result.output and len(result.output) < 2000


def test_verify_removes_what_a_killed_write_left(w, tmp_path):
    shutil.copytree(w["good"] / "pool", tmp_path / "pool")
    versions = tmp_path / "pool" / "versions"
    stale = versions / ".staging-999999999-abc12_yz"  # what mkdtemp names, its writer gone
    stale.mkdir()
    (stale / "half.parquet").write_bytes(b"half")
    users = versions / ".staging-notes"  # a name enquery never makes: the user's
    users.mkdir()
    (users / "notes.txt").write_text("mine")
    (versions / ".staging-1-abcdefgh").symlink_to(users)  # a link is never followed
    result = runner.invoke(app, ["datasets", "verify", str(tmp_path / "pool")])
    assert result.exit_code == 0 and "removed" in result.output and not stale.exists()
    assert (users / "notes.txt").read_text() == "mine"
    assert (versions / ".staging-1-abcdefgh").is_symlink()


def test_internal_errors_say_they_are_bugs(monkeypatch):
    import enquery.jobs.evaluate as job

    def broken(*args, **kwargs):
        raise KeyError("oops")

    monkeypatch.setattr(job, "evaluate_checkpoint", broken)
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "1"])
    assert result.exit_code == 1 and "internal error (a bug in enquery" in result.output
    assert "Traceback" not in result.output
    debug = runner.invoke(app, ["--debug", "evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "1"])
    assert isinstance(debug.exception, KeyError)  # --debug lets the traceback through


def test_truncated_training_state_is_refused(tmp_path):
    out = tmp_path / "run"
    args = ["train-raw", "--out", str(out), "--raw.steps", "64", "--raw.eval-every", "64",
            "--raw.eval-episodes", "1"]
    assert runner.invoke(app, args).exit_code == 0
    buffer = out / "state" / "buffer.npz"
    buffer.write_bytes(buffer.read_bytes()[:1000])
    result = runner.invoke(app, [*args[:4], "128", *args[5:], "--resume"])
    assert result.exit_code == 2 and "unreadable training state" in result.output
    assert "Traceback" not in result.output


def test_reward_model_with_nan_normalisation_is_refused(w, tmp_path):
    model = tmp_path / "rm"
    shutil.copytree(paths.CARDS / "reward_enq_oracle", model)
    config = json.loads((model / "config.json").read_text())
    config["normalisation"]["mean"] = [float("nan")] * len(config["normalisation"]["mean"])
    (model / "config.json").write_text(json.dumps(config))  # Python writes the NaN literal
    result = runner.invoke(app, ["score", str(model), str(w["good"] / "pool")])
    assert result.exit_code == 2 and "finite means" in result.output, result.output


def test_a_single_label_trains_with_standard_json(w, tmp_path):
    one = tmp_path / "one"
    write_labels(one, read_queries(w["good"] / "q"), {0: 1.0}, teacher="oracle")
    result = runner.invoke(app, ["train-reward", "--preferences", str(one), "--out",
                                 str(tmp_path / "rm"), "--reward.steps", "5"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output[result.output.index("{"):])  # standard JSON: no NaN
    assert report["test_accuracy"] is None and report["test_pairs"] == 0
    config = (tmp_path / "rm" / "config.json").read_text()
    assert "NaN" not in config and json.loads(config)["meta"]["test_accuracy"] is None


def test_overwrite_replaces_only_enquerys_own_output(w, tmp_path):
    """The valid side of the output rule: a new path is written; the same path again needs
    --overwrite, and then only because enquery wrote it."""
    out = tmp_path / "s.json"
    args = ["score", str(paths.CARDS / "reward_enq_oracle"), str(w["good"] / "pool"), "--json",
            str(out)]
    assert runner.invoke(app, args).exit_code == 0
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "pass --overwrite" in _flat(again.output)
    assert runner.invoke(app, [*args, "--overwrite"]).exit_code == 0
    assert json.loads(out.read_text())["kind"] == "scores"


def test_a_changed_setting_into_a_run_folder_is_refused(tmp_path):
    from enquery.checkpoints.folder import CheckpointError, claim_run_folder

    run = tmp_path / "run"
    claim_run_folder(run, "pipeline-run", {"align": {"lam": 0.25}})
    claim_run_folder(run, "pipeline-run", {"align": {"lam": 0.25}})  # the same: resumes
    with pytest.raises(CheckpointError, match=r"align.lam 0.25 -> 0.5.*--overwrite"):
        claim_run_folder(run, "pipeline-run", {"align": {"lam": 0.5}})
    claim_run_folder(run, "pipeline-run", {"align": {"lam": 0.5}}, overwrite=True)


def test_the_python_api_raises_enquerys_errors_naming_the_argument(tmp_path):
    import gymnasium as gym

    import enquery
    import enquery.envs  # registers the env id
    from enquery.errors import InvalidInputError

    env = gym.make("enquery/SocialNav-v0")
    with pytest.raises(InvalidInputError, match="seed must be an integer >= 0"):
        enquery.record_episode(env, lambda obs: [1.0, 0.0], seed=-1)
    with pytest.raises(InvalidInputError, match="the policy returned 'abc'"):
        enquery.record_episode(env, lambda obs: "abc", seed=0)
    with pytest.raises(InvalidInputError, match=r"unknown setting\(s\) \['bogus'\]"):
        enquery.train_reward_model("enq_labels_oracle@v0001", out=tmp_path / "rm", bogus=1)
    assert not (tmp_path / "rm").exists()


def test_a_busy_labelling_port_leaves_no_journal(w, tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = runner.invoke(app, ["label", "--queries", str(w["good"] / "q"), "--labels.teacher",
                                     "human", "--port", str(port), "--out", str(tmp_path / "l")])
    assert result.exit_code == 2 and f"127.0.0.1:{port}: the port is in use" in _flat(result.output)
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor its journal


def _full_disk(tmp_path: Path):
    """A 256 KB tmpfs when this runs as root and may mount one, else None."""
    import os
    import subprocess

    mount = tmp_path / "small"
    mount.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs",
                                            str(mount)], capture_output=True).returncode:
        return None
    return mount


@pytest.mark.parametrize("case", ["label", "score", "train-reward", "query-segments",
                                  "train-raw"])
def test_a_full_disk_is_one_clear_error_and_leaves_nothing(w, tmp_path, monkeypatch, request, case):
    """ENOSPC (a real full tmpfs where the test may mount one, else a simulated one) is one
    ``error:`` line naming the output, exit code 2, and nothing is left there."""
    import errno
    import subprocess

    disk = _full_disk(tmp_path)
    if disk is not None:
        request.addfinalizer(lambda: subprocess.run(["umount", str(disk)], check=False))
        with (disk / "filler").open("wb", buffering=0) as filler:  # fill it to the last byte
            for size in (65_536, 4_096, 512, 64, 8, 1):
                with contextlib.suppress(OSError):
                    while filler.write(bytes(size)):
                        pass
        where = disk
    else:  # simulated: the disk fills up when enquery flushes what it wrote (fsync)
        import os

        def full(fd):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(os, "fsync", full)
        where = tmp_path / "disk"
        where.mkdir()
    outputs = {"label": ["label", "--queries", str(w["good"] / "q"), "--out", str(where / "o")],
               "score": ["score", str(paths.CARDS / "reward_enq_oracle"), str(w["good"] / "pool"),
                         "--json", str(where / "o.json")],
               "train-reward": ["train-reward", "--preferences", str(w["good"] / "labels"),
                                "--out", str(where / "o"), "--reward.steps", "5"],
               "query-segments": ["query", "segments", "--bl.episodes", "2", "--bl.queries", "2",
                                  "--out", str(where / "o")],
               "train-raw": ["train-raw", "--raw.steps", "64", "--raw.eval-every", "64",
                             "--raw.eval-episodes", "1", "--td3.learning-starts", "32",
                             "--out", str(where / "o")]}
    before = sorted(p.name for p in where.iterdir())
    result = runner.invoke(app, outputs[case])
    text = _flat(result.output)
    assert result.exit_code == 2 and "No space left on device" in text, text
    assert str(where / "o") in text and "internal error" not in text
    assert sorted(p.name for p in where.iterdir()) == before  # nothing left behind


def test_a_failed_label_run_keeps_a_persons_answers(w, tmp_path, monkeypatch):
    """A journal with answers is a person's work: a failure after labelling never removes it."""
    import enquery.jobs.queries as job

    out = tmp_path / "l"
    journal = out.with_name(out.name + ".journal.jsonl")

    def answered_then_disk_full(*args, **kwargs):
        journal.write_text('{"journal": 1}\n{"query_id": 0, "answer": "A"}\n')
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(job, "label_queries", answered_then_disk_full)
    result = runner.invoke(app, ["label", "--queries", str(w["good"] / "q"),
                                 "--labels.teacher", "human", "--out", str(out)])
    assert result.exit_code == 2 and "No space left on device" in result.output
    assert journal.read_text().count("\n") == 2  # kept, answers and all


def test_a_failed_command_leaves_a_concurrent_runs_folder(w, tmp_path, monkeypatch):
    """The clean-up removes what the command made, and the folders on the way only while they
    are empty: another run that appeared beside it meanwhile stays."""
    import enquery.jobs.queries as job

    runs = tmp_path / "runs"  # does not exist when the command starts

    def refused_after_another_run_started(*args, **kwargs):
        (runs / "other-run").mkdir(parents=True)
        (runs / "other-run" / "result.json").write_text("{}\n")
        (runs / "labels").mkdir()
        raise job.InvalidInputError("refused late")

    monkeypatch.setattr(job, "label_queries", refused_after_another_run_started)
    result = runner.invoke(app, ["label", "--queries", str(w["good"] / "q"), "--out",
                                 str(runs / "labels")])
    assert result.exit_code == 2 and "refused late" in result.output
    assert not (runs / "labels").exists() and (runs / "other-run" / "result.json").is_file()
