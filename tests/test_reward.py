import math

import numpy as np
import pytest
import torch

from enquery.checkpoints import CheckpointError
from enquery.envs import evaluation_scenes
from enquery.queries.segments import segment_queries
from enquery.recipes import with_recipe
from enquery.reward.bradley_terry import bradley_terry_loss, preference_accuracy, segment_returns
from enquery.reward.model import RewardModel
from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController
from enquery.teachers import Oracle


def test_loss_and_accuracy_match_hand_computation():
    # 3 pairs with step rewards: A = [1, 2], [0], [1]; B = [0], [1, 1], [1].
    steps_a = torch.tensor([1.0, 2.0, 0.0, 1.0])
    ids_a = torch.tensor([0, 0, 1, 2])
    steps_b = torch.tensor([0.0, 1.0, 1.0, 1.0])
    ids_b = torch.tensor([0, 1, 1, 2])
    ra, rb = segment_returns(steps_a, ids_a, 3), segment_returns(steps_b, ids_b, 3)
    assert ra.tolist() == [3.0, 0.0, 1.0] and rb.tolist() == [0.0, 2.0, 1.0]
    labels = torch.tensor([1.0, 1.0, 0.5])
    sig = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    expected = -(math.log(sig(3)) + math.log(sig(-2)) + (0.5 * math.log(0.5) * 2)) / 3
    assert float(bradley_terry_loss(ra, rb, labels)) == pytest.approx(expected, rel=1e-6)
    # Equal labels do not count for accuracy: pair 0 right, pair 1 wrong.
    assert preference_accuracy(ra, rb, labels) == 0.5


def _oracle_pairs(seed, count):
    rng = np.random.default_rng(seed)
    pool = rollout(GoToGoalController(), evaluation_scenes(seed, 12))
    oracle = Oracle()
    out = []
    from enquery.queries.dataset import slice_trajectory

    for p in segment_queries(pool, count, 20, rng):
        a = slice_trajectory(pool[p.a.episode], p.a.start, p.a.stop)
        b = slice_trajectory(pool[p.b.episode], p.b.start, p.b.stop)
        pref = oracle(a, b, rng)
        if pref != 0.5:
            out.append((a, b, pref))
    return out


@pytest.fixture(scope="module")
def trained():
    train = _oracle_pairs(1, 120)
    # The paper's epoch budget (at a higher learning rate): the epoch bookkeeping is tested here.
    cfg = with_recipe(RewardTrainConfig(epochs=10, learning_rate=1e-3), "paper")
    model, history = train_reward_model(train, RewardTrainConfig(
        **{**cfg.__dict__, "learning_rate": 1e-3}))
    return model, history


@pytest.mark.parametrize("recipe", ["default", "human"])
def test_recipes_learn_the_oracle_well_above_chance(recipe):
    cfg = RewardTrainConfig() if recipe == "default" else RewardTrainConfig().human()
    model, history = train_reward_model(_oracle_pairs(1, 120), cfg)
    held_out = _oracle_pairs(2, 120)
    correct = sum((model.score(a).sum() > model.score(b).sum()) == (p == 1.0)
                  for a, b, p in held_out)
    n = len(held_out)
    assert (correct - n / 2) / math.sqrt(n / 4) > 3, (correct, n)
    if recipe == "human":
        assert history[-1]["step"] == cfg.steps and model.meta["best_epoch"] == cfg.steps
    else:  # 120 pairs of a deterministic teacher: strong evidence, a chosen L2 strength
        evidence = model.meta["evidence"]
        assert evidence["p_value"] <= 0.05 and evidence["alpha"] in cfg.l2_grid


def test_oracle_preference_is_learned_well_above_chance(trained):
    model, history = trained
    held_out = _oracle_pairs(2, 120)  # other scenes, other segments
    correct = sum((model.score(a).sum() > model.score(b).sum()) == (p == 1.0)
                  for a, b, p in held_out)
    n = len(held_out)
    # One-sided binomial test against chance (p = 0.5): z > 3.
    z = (correct - n / 2) / math.sqrt(n / 4)
    assert z > 3, (correct, n)
    assert history[0]["epoch"] == 1 and 1 <= model.meta["best_epoch"] <= 10


def test_normalised_to_zero_mean_unit_std_on_training_states(trained):
    model, _ = trained
    pairs = _oracle_pairs(1, 120)
    obs = np.concatenate([s.observations[:-1] for a, b, _ in pairs for s in (a, b)])
    act = np.concatenate([s.actions for a, b, _ in pairs for s in (a, b)])
    scores = model.rewards(obs, act)
    # The training split holds 80 % of these pairs, so the statistics are close, not exact.
    assert abs(scores.mean()) < 0.2 and 0.8 < scores.std() < 1.2


def test_save_load_score_identical(tmp_path, trained):
    model, _ = trained
    model.save(tmp_path / "rm", card="card")
    loaded = RewardModel.load(tmp_path / "rm")
    traj = rollout(GoToGoalController(), evaluation_scenes(3, 1))[0]
    assert np.array_equal(model.score(traj), loaded.score(traj))
    assert evaluate(loaded, _oracle_pairs(2, 20)) == evaluate(model, _oracle_pairs(2, 20))


def test_bad_inputs(tmp_path, trained):
    with pytest.raises(ValueError, match="at least one preference"):
        train_reward_model([])
    model, _ = trained
    with pytest.raises(ValueError, match=r"expects \(N, 34\)"):
        model.rewards(np.zeros((3, 22)), np.zeros((3, 2)))
    model.save(tmp_path / "rm", card="card")
    (tmp_path / "rm" / "model.safetensors").write_bytes(b"junk")
    with pytest.raises(CheckpointError, match=r"model\.safetensors"):
        RewardModel.load(tmp_path / "rm")


def test_score_cli_and_wrong_observation_size(tmp_path):
    from typer.testing import CliRunner

    from enquery import paths
    from enquery.cli import app
    from enquery.reward.model import RewardNet, RewardNetConfig

    runner = CliRunner()
    RewardModel([RewardNet(RewardNetConfig())], [0.0], [1.0], {}).save(tmp_path / "ok", card="c")
    out = tmp_path / "scores.json"
    result = runner.invoke(app, ["score", str(tmp_path / "ok"), f"{paths.DATASETS / 'bl_pool'}@v0001",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    import json

    report = json.loads(out.read_text())
    assert len(report["episodes"]) == 100
    first = report["episodes"][0]
    assert first["return"] == pytest.approx(sum(first["rewards"]), abs=1e-3)
    frames = paths.DATASETS / "bl_pool" / "versions" / "v0001" / "data" / "chunk-000" / "file-000.parquet"
    single = runner.invoke(app, ["score", str(tmp_path / "ok"), str(frames), "--json",
                                 str(tmp_path / "single.json")])
    assert single.exit_code == 0, single.output
    by_file = json.loads((tmp_path / "single.json").read_text())["episodes"]
    assert [e["return"] for e in by_file] == pytest.approx([e["return"] for e in report["episodes"]],
                                                           abs=1e-3)
    RewardModel([RewardNet(RewardNetConfig(obs_dim=22))], [0.0], [1.0], {}).save(
        tmp_path / "bad", card="c")
    result = runner.invoke(app, ["score", str(tmp_path / "bad"), str(paths.DATASETS / "bl_pool")])
    assert result.exit_code == 2 and "observations of size 34" in result.output
    assert "expects 22" in result.output


def test_reward_ensemble_option(tmp_path):
    pairs = _oracle_pairs(1, 40)
    model, _ = train_reward_model(pairs, RewardTrainConfig(steps=30, ensemble=3, inputs="human"))
    assert len(model.nets) == 3 and len(model.meta["best_epoch"]) == 3
    traj = rollout(GoToGoalController(), evaluation_scenes(3, 1))[0]
    spread = model.uncertainty(traj.observations[:-1], traj.actions)
    assert spread.shape == (len(traj),) and (spread > 0).all()
    model.save(tmp_path / "ens", card="c")
    assert np.array_equal(RewardModel.load(tmp_path / "ens").score(traj), model.score(traj))


def test_input_normalisation_is_fitted_saved_and_checked(tmp_path):
    import json

    from enquery.checkpoints.folder import WEIGHTS_FILE
    from enquery.reward.model import RewardNet, RewardNetConfig

    pairs = _oracle_pairs(1, 30)
    model, _ = train_reward_model(pairs, RewardTrainConfig(steps=20, normalise_inputs=True,
                                                           inputs="human"))
    net = model.nets[0]
    states = np.concatenate([t.observations[:-1] for p in pairs for t in p[:2]])
    # Fitted on the training states: d_h (index 2) is standardised, constant features keep 1.
    assert float(net.input_shift[2]) == pytest.approx(states[:, 2].mean(), rel=1e-5)
    assert float(net.input_scale[2]) == pytest.approx(states[:, 2].std(), rel=1e-4)
    model.save(tmp_path / "rm", card="c")
    loaded = RewardModel.load(tmp_path / "rm")
    traj = pairs[0][0]
    assert np.array_equal(loaded.score(traj), model.score(traj))
    assert loaded.content_hash() == model.content_hash()
    # Without the option the buffers are not part of the checkpoint (older checkpoints load).
    plain = RewardNet(RewardNetConfig())
    assert "input_shift" not in plain.state_dict()
    # A zero scale would divide by zero: refused on load, naming the weights file.
    from safetensors.torch import load_file, save_file

    weights = load_file(tmp_path / "rm" / WEIGHTS_FILE)
    weights["member0.input_scale"][2] = 0.0
    save_file(weights, tmp_path / "rm" / WEIGHTS_FILE)
    manifest = tmp_path / "rm" / "config.json"
    assert json.loads(manifest.read_text())["net"]["normalise_inputs"] is True
    with pytest.raises(CheckpointError, match="input normalisation"):
        RewardModel.load(tmp_path / "rm")


def test_the_detour_path_feature_scores_saves_and_loads(tmp_path):
    """Column 8 as "detour" is v (1 - cos b_g): zero while heading straight for the goal; a
    saved model keeps the choice, and the content hash tells the two apart."""
    from enquery.reward.features import feature_names, nav_features
    from enquery.reward.model import RewardNet, RewardNetConfig

    obs = torch.zeros(3, 34)
    obs[:, 0] = 0.5
    obs[:, 1] = torch.tensor([0.0, 0.5, 1.0])  # goal bearing / pi: ahead, left, behind
    obs[:, 2], obs[:, 4:] = 0.3, 0.5
    actions = torch.tensor([[1.0, 0.0]] * 3)  # full speed, 0.5 m/s
    speed = nav_features(obs, actions)[:, 8]
    detour = nav_features(obs, actions, path="detour")[:, 8]
    assert torch.allclose(speed, torch.full((3,), 0.5))
    assert torch.allclose(detour, torch.tensor([0.0, 0.5, 1.0]), atol=1e-6)
    assert feature_names("detour")[8] == "detour" and feature_names()[8] == "speed"
    with pytest.raises(ValueError, match="path feature"):
        nav_features(obs, actions, path="length")

    nets = {p: RewardNet(RewardNetConfig(inputs="features", path_feature=p))
            for p in ("speed", "detour")}
    for net in nets.values():
        with torch.no_grad():
            net.linear.weight[0, 8] = -1.0
    models = {p: RewardModel([n], [0.0], [1.0], {}) for p, n in nets.items()}
    assert models["speed"].content_hash() != models["detour"].content_hash()
    models["detour"].save(tmp_path / "m", "card")
    loaded = RewardModel.load(tmp_path / "m")
    assert loaded.nets[0].config.path_feature == "detour"
    assert np.allclose(loaded.rewards(obs.numpy(), actions.numpy()), [0.0, -0.5, -1.0], atol=1e-6)
    models["speed"].save(tmp_path / "s", "card")
    assert "path_feature" not in (tmp_path / "s" / "config.json").read_text()
    with pytest.raises(Exception, match="path_feature"):
        RewardTrainConfig(path_feature="length")


def test_the_clearance_radius_scores_saves_and_loads(tmp_path):
    """Column 14 is max(0, r - nearest lidar reading) for the radius r; a saved model keeps r,
    the default r is left out of config.json (older checkpoints read back as written), and the
    content hash tells radii apart."""
    from enquery.reward.features import CLEARANCE_RADIUS, feature_names, nav_features
    from enquery.reward.model import RewardNet, RewardNetConfig

    obs = torch.zeros(3, 34)
    obs[:, 0], obs[:, 2] = 0.5, 0.3
    obs[:, 4:] = 1.0
    obs[:, 10] = torch.tensor([0.2, 0.6, 1.2]) / 6.0  # nearest readings 0.2, 0.6, 1.2 m
    actions = torch.zeros(3, 2)
    assert torch.allclose(nav_features(obs, actions)[:, 14], torch.tensor([0.55, 0.15, 0.0]))
    assert torch.allclose(nav_features(obs, actions, clearance_radius=0.5)[:, 14],
                          torch.tensor([0.3, 0.0, 0.0]))
    assert feature_names(clearance_radius=0.5)[14] == "obstacle_within_0.5m"
    assert feature_names()[14] == f"obstacle_within_{CLEARANCE_RADIUS:g}m"
    with pytest.raises(ValueError, match="clearance radius"):
        nav_features(obs, actions, clearance_radius=0.0)

    models = {}
    for r in (CLEARANCE_RADIUS, 0.5):
        net = RewardNet(RewardNetConfig(inputs="features", clearance_radius=r))
        with torch.no_grad():
            net.linear.weight[0, 14] = -1.0
        models[r] = RewardModel([net], [0.0], [1.0], {})
    assert models[CLEARANCE_RADIUS].content_hash() != models[0.5].content_hash()
    models[0.5].save(tmp_path / "m", "card")
    loaded = RewardModel.load(tmp_path / "m")
    assert loaded.nets[0].config.clearance_radius == 0.5
    assert np.allclose(loaded.rewards(obs.numpy(), actions.numpy()), [-0.3, 0.0, 0.0], atol=1e-6)
    models[CLEARANCE_RADIUS].save(tmp_path / "d", "card")
    assert "clearance_radius" not in (tmp_path / "d" / "config.json").read_text()
    with pytest.raises(Exception, match="clearance"):
        RewardTrainConfig(clearance_radius=-1.0)
