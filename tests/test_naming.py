"""One naming rule for every input that names an artefact: a path here, else a shipped name,
either with an optional @vNNNN pin (enquery.paths.resolve), on the command line and in the
Python API, from a folder outside the checkout."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.cli import app


def test_a_path_here_wins_and_a_bare_name_is_a_shipped_artefact(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert paths.resolve("pi_raw") == str(paths.CARDS / "pi_raw")
    assert paths.resolve("enq_labels_oracle@v0002") == f"{paths.DATASETS / 'enq_labels_oracle'}@v0002"
    assert paths.resolve("no_such_thing@v0001") == "no_such_thing@v0001"  # for its reader to report
    assert paths.resolve("runs/pi_raw") == "runs/pi_raw"  # a path of two parts is a path
    (tmp_path / "pi_raw").mkdir()
    assert paths.resolve("pi_raw") == "pi_raw"  # the user's own folder of that name
    assert paths.resolve_path(Path("reward_enq_oracle")) == paths.CARDS / "reward_enq_oracle"


def test_commands_take_shipped_names(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    for args in (["record", "enq_labels_oracle@v0001", "--out", "r.rrd"],
                 ["evaluate", "pi_raw", "--evaluation.episodes", "1"],
                 ["datasets", "list", "enq_labels_oracle"],
                 ["score", "reward_enq_oracle", "enq_pool@v0001"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
    assert (tmp_path / "r.rrd").stat().st_size > 0
    missing = runner.invoke(app, ["align", "--reward-model", "no_such_model", "--out", "a"])
    assert missing.exit_code == 2 and "no_such_model" in missing.output


@pytest.mark.slow
def test_train_reward_takes_a_pinned_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["train-reward", "--preferences", "enq_labels_oracle@v0002",
                                      "--out", "rm", "--no-diagnostics"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "rm" / "model.safetensors").is_file()


def test_the_api_loads_a_policy_and_records_by_name(tmp_path, monkeypatch):
    import numpy as np

    import enquery

    monkeypatch.chdir(tmp_path)
    policy = enquery.load_policy("pi_raw")
    assert policy.act(np.zeros((3, policy.env_config.obs_dim), np.float32)).shape == (3, 2)
    out = enquery.record("enq_labels_oracle@v0001", tmp_path / "pairs.rrd")
    assert out.is_file() and out.stat().st_size > 0
    rollouts = enquery.record("pi_raw", tmp_path / "rollouts.rrd", episodes=1)
    assert rollouts.stat().st_size > 0


def test_padded_pairs_score_as_the_trajectories_do():
    """collate_padded's tensors hold each segment's steps, masked: a reward model's masked sum
    over them is its per-step score of the segment itself."""
    import numpy as np
    from torch.utils.data import DataLoader

    import enquery

    pairs = enquery.load_preferences("enq_labels_oracle@v0001")
    rm = enquery.load_reward_model("reward_enq_oracle")
    batch = next(iter(DataLoader(pairs, batch_size=5, collate_fn=pairs.collate_padded)))
    b, longest, dim = batch["obs_a"].shape
    assert b == 5 and dim == rm.obs_dim and batch["act_b"].shape == (5, longest, 2)
    for i in range(5):
        a, other, label = pairs[i]
        assert int(batch["mask_a"][i].sum()) == len(a.actions)
        assert int(batch["mask_b"][i].sum()) == len(other.actions)
        assert float(batch["label"][i]) == label
        steps = batch["mask_a"][i].numpy()
        padded = rm.rewards(batch["obs_a"][i].numpy()[steps], batch["act_a"][i].numpy()[steps])
        np.testing.assert_allclose(padded, rm.score(a), rtol=1e-5, atol=1e-6)
    assert not batch["mask_a"].all() or not batch["mask_b"].all()  # segments differ in length
