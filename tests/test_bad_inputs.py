"""Every command refuses bad input of each class with exit code 2, one message naming the file
or argument, no traceback, and nothing written.

Classes: a missing path, a file or folder of the wrong kind, a binary config, a corrupt or
malformed dataset (a flipped bit, a manifest without ``files``, a labels table without its
``preference`` column, a preference outside {0, 0.5, 1}, a missing or malformed version), an
argument out of range (negative seed, huge episode counts, non-finite sizes, bad lists), an
output that cannot be written, a truncated training state.
"""

from __future__ import annotations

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
from enquery.cli.common import MAX_EPISODES
from enquery.datasets.pool import write_pool
from enquery.datasets.versions import MANIFEST, content_hash, open_version
from enquery.envs import evaluation_scenes
from enquery.envs.scene import MAX_SCENES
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
    return {"root": root, "missing": root / "missing", "user": root / "user",
            "binary": root / "binary", "file": root / "file", "good": root / "good",
            **{n.replace("-", "_"): root / n / "labels" for n in (
                "flipped", "no-files", "no-preference", "odd-preference", "bad-latest")}}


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
    ("train-ensemble --raw {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("streamplot {missing} --out {out}.png", "{missing}: not a checkpoint folder"),
    ("record {missing} --out {out}.rrd", "{missing}"),
    ("pipeline --preset tiny --preferences {missing} --out {out}", "{missing}"),
    ("query-efficiency --enq {missing} --out {out}", "{missing}: does not exist"),
    ("query active --source {missing} --out {out}", "{missing}: not a checkpoint folder"),
    ("query active --method bl --source {missing} --out {out}", "{missing}: not a checkpoint folder"),
    # a file or folder of the wrong kind
    ("evaluate {user}", "{user}/config.json: missing"),
    ("datasets list {user}", "{user}: is not a versioned dataset"),
    ("label --queries {good}/labels --out {out}", "not a query dataset"),
    ("train-reward --preferences {good}/q --out {out}", "not a preference-label dataset"),
    ("score @reward {file}", "{file}"),
    ("record {user} --out {out}.rrd", "{user}"),
    ("label --queries {good}/q --teacher nobody --out {out}", "unknown teacher 'nobody'"),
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
    ("evaluate @raw --seed -1", "--seed"),
    ("evaluate @raw --episodes 999999999999999999999", "--episodes"),
    ("streamplot --scene 2026:-1 --out {out}.png", "--scene '2026:-1'"),
    ("streamplot --size inf --out {out}.png", "size <= 100"),
    ("align --reward-model @reward --lambda 2 --out {out}", "'--lambda'"),
    ("train-ensemble --members 1 --out {out}", "'--members'"),
    ("train-ensemble --kappa nan --out {out}", "'--kappa'"),
    ("ensemble-grid --kappas -1 --out {out}", "--kappas"),
    ("ensemble-grid --steps 0 --out {out}", "--steps"),
    ("ensemble-grid --kappas abc --out {out}", "'abc' is not a float"),
    ("query-efficiency --counts 0 --out {out}", "--counts"),
    ("pipeline --preset nosuch --out {out}", "unknown preset 'nosuch'"),
    ("pipeline --preset tiny --align.lam abc --out {out}", "align.lam"),
    ("pipeline --preset tiny --align.nofield 1 --out {out}", "align.nofield"),
    ("alignment-table --out {out} --queries 999", "the table asks for N_Q = 999"),
    ("alignment-table --out {out} --repeats 0", "repeats"),
    ("query active --select margin --out {out}", "select must be one of"),
    ("query active --queries 2 --rounds 5 --out {out}", "rounds <= queries"),
    ("query active --teacher nobody --out {out}", "unknown teacher 'nobody'"),
    ("query active --method nope --out {out}", "method must be one of"),
    ("active-queries --out {out} --selections foo", "selections must be some of"),
    ("active-queries --out {out} --counts 6,3", "counts must increase"),
    ("active-queries --out {out} --align_cells enq-nope", "align cell 'enq-nope'"),
    # outputs that cannot be written
    ("train-raw --out {file}/run --steps 64", "{file} is a file"),
    ("evaluate @raw --episodes 1 --json {file}/m.json", "--json"),
    ("record @raw --episodes 1 --out {file}/x.rrd", "{file} is a file"),
    ("streamplot --out {file}/x.png", "{file} is a file"),
    ("train-reward --preferences {good}/labels --out {file}/rm", "{file} is a file"),
    ("query segments --episodes 2 --out {file}/q", "{file} is a file"),
    ("query active --out {file}/q", "{file} is a file"),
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
    result = runner.invoke(app, _args(line, w, out))
    text = _flat(result.output)
    assert result.exit_code == 2, text
    assert _flat(expected.format(out=out, **w)) in text, text
    assert "Traceback" not in result.output and "internal error" not in text
    assert not any(p.name.startswith("out") for p in tmp_path.iterdir()), "something was written"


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


def test_verify_removes_what_a_killed_write_left(w, tmp_path):
    shutil.copytree(w["good"] / "pool", tmp_path / "pool")
    stale = tmp_path / "pool" / "versions" / ".staging-999999999-abc"
    stale.mkdir()
    (stale / "half.parquet").write_bytes(b"half")
    result = runner.invoke(app, ["datasets", "verify", str(tmp_path / "pool")])
    assert result.exit_code == 0 and "removed" in result.output and not stale.exists()


def test_internal_errors_say_they_are_bugs(monkeypatch):
    import enquery.jobs.evaluate as job

    def broken(*args, **kwargs):
        raise KeyError("oops")

    monkeypatch.setattr(job, "evaluate_checkpoint", broken)
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--episodes", "1"])
    assert result.exit_code == 1 and "internal error (a bug in enquery" in result.output
    assert "Traceback" not in result.output
    debug = runner.invoke(app, ["--debug", "evaluate", str(paths.RAW_POLICY), "--episodes", "1"])
    assert isinstance(debug.exception, KeyError)  # --debug lets the traceback through


def test_truncated_training_state_is_refused(tmp_path):
    out = tmp_path / "run"
    args = ["train-raw", "--out", str(out), "--steps", "64", "--eval-every", "64",
            "--eval-episodes", "1"]
    assert runner.invoke(app, args).exit_code == 0
    buffer = out / "state" / "buffer.npz"
    buffer.write_bytes(buffer.read_bytes()[:1000])
    result = runner.invoke(app, [*args[:4], "128", *args[5:], "--resume"])
    assert result.exit_code == 2 and "unreadable training state" in result.output
    assert "Traceback" not in result.output


def test_episode_bound_matches_the_scene_bound():
    assert MAX_EPISODES == MAX_SCENES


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
                                 str(tmp_path / "rm"), "--steps", "5"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output[result.output.index("{"):])  # standard JSON: no NaN
    assert report["test_accuracy"] is None and report["test_pairs"] == 0
    config = (tmp_path / "rm" / "config.json").read_text()
    assert "NaN" not in config and json.loads(config)["meta"]["test_accuracy"] is None
