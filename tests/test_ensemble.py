import numpy as np
import pytest
import torch
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from enquery.agents.ensemble.ensemble_td3 import Batch, EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig, gmdr_loss, pairwise_diversity
from enquery.agents.policy_io import build_model
from enquery.agents.td3 import TD3Config
from enquery.envs import EnvConfig

CFG = EnvConfig()
TD3 = TD3Config(buffer_size=10, batch_size=16)


def test_gmdr_matches_hand_computation():
    # Two members, action dim 2, one state each; member 0 on its state: (0.5, 0),
    # member 1 on member 0's state: (0, 0) -> diversity for member 0 = 0.25.
    own = torch.tensor([[[0.5, 0.0]], [[1.0, 1.0]]])
    others = torch.tensor([
        [[[0.5, 0.0]], [[0.0, -1.0]]],  # member 0's actions on states of members 0, 1
        [[[0.0, 0.0]], [[1.0, 1.0]]],   # member 1's actions on states of members 0, 1
    ])
    div = pairwise_diversity(own, others)
    assert torch.allclose(div, torch.tensor([[0.25], [1.0 + 4.0]]))
    cfg = GMDRConfig(kappa=0.0625)
    d_goal = torch.tensor([[4.0], [0.0]])
    loss = gmdr_loss(own, others, d_goal, cfg)
    kt = 0.0625 / 4
    assert torch.allclose(loss, torch.tensor([-kt * (4 / 8 + 0.25) * 0.25, -kt * 0.25 * 5.0]))


def _batch(rng, members, b=16):
    obs = torch.as_tensor(rng.uniform(0, 1, (members, b, CFG.obs_dim)), dtype=torch.float32)
    return Batch(
        observations=obs,
        actions=torch.as_tensor(rng.uniform(-1, 1, (members, b, 2)), dtype=torch.float32),
        rewards=torch.as_tensor(rng.normal(size=(members, b, 1)), dtype=torch.float32),
        next_observations=torch.as_tensor(rng.uniform(0, 1, (members, b, CFG.obs_dim)),
                                          dtype=torch.float32),
        dones=torch.as_tensor(rng.random((members, b, 1)) < 0.2, dtype=torch.float32),
    )


def test_kappa_zero_member_update_equals_sb3_td3_update():
    rng = np.random.default_rng(0)
    model = build_model(CFG, TD3, seed=1)
    ens = EnsembleTD3(1, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0), CFG.distance_scale)
    ens.load_members([model.policy.state_dict()])
    batches = [_batch(rng, 1) for _ in range(4)]
    samples = iter([ReplayBufferSamples(b.observations[0], b.actions[0], b.next_observations[0],
                                        b.dones[0], b.rewards[0]) for b in batches])
    model.replay_buffer.sample = lambda *a, **k: next(samples)  # the same batches for SB3
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    torch.manual_seed(7)
    model.train(gradient_steps=4, batch_size=16)
    torch.manual_seed(7)
    for b in batches:
        ens.update(b)
    ours = ens.member_state(0)
    for key, value in model.policy.state_dict().items():
        # float32 rounding only (the sums run in another order; the float64 test below shows
        # the same gradients to 1e-12): Adam's normalised step turns a near-zero gradient's
        # rounding into up to ~1e-6 of weight change over 4 steps (lr 1e-3).
        assert torch.allclose(ours[key], value, atol=1e-5, rtol=1e-5), (key, (ours[key] - value).abs().max())


def test_batched_networks_equal_sb3_networks_in_float64():
    # Three different members through the fused layers (block-diagonal streams, stacked critic
    # heads) against each member's own SB3 actor and critics: outputs and every gradient.
    from enquery.agents.ensemble.batched_nets import member_state_dict

    models = [build_model(CFG, TD3, seed=s) for s in (1, 2, 3)]
    ens = EnsembleTD3(3, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0), CFG.distance_scale)
    ens.load_members([m.policy.state_dict() for m in models])
    ens.actor.double()
    ens.critic.double()
    rng = np.random.default_rng(5)
    obs = torch.as_tensor(rng.uniform(0, 1, (3, 16, CFG.obs_dim)))
    act = torch.as_tensor(rng.uniform(-1, 1, (3, 16, 2)))
    q = ens.critic.q_values(obs, act)  # (E, 2, B)
    a = ens.actor(obs)
    (q.square().sum() + a.pow(3).sum()).backward()
    assert torch.allclose(ens.critic.q1(obs, act)[..., 0], q[:, 0], atol=1e-12)
    for p in (*ens.actor.parameters(), *ens.critic.parameters()):
        p.data = p.grad  # read the gradients through the SB3 key views
    for i, model in enumerate(models):
        policy = model.policy.double()
        x = torch.cat([policy.critic.features_extractor(obs[i]), act[i]], dim=1)
        qs = [qf(x) for qf in policy.critic.q_networks]
        mu = policy.actor.mu(policy.actor.features_extractor(obs[i]))
        assert torch.allclose(a[i], mu, atol=1e-12)
        for j, qj in enumerate(qs):
            assert torch.allclose(q[i, j], qj[:, 0], atol=1e-12)
        (sum(qj.square().sum() for qj in qs) + mu.pow(3).sum()).backward()
        grads = member_state_dict(ens.views, i)
        for name, param in (*policy.actor.named_parameters(prefix="actor"),
                            *policy.critic.named_parameters(prefix="critic")):
            assert torch.allclose(grads[name], param.grad, atol=1e-12), name
    # the streams' off-diagonal blocks get no gradient, so they stay zero
    w = ens.critic.features.width
    for grad, (_, polar_in) in zip(ens.critic.features.weights, ens.critic.features.splits, strict=True):
        assert not grad[:, :w, polar_in:].any() and not grad[:, w:, :polar_in].any()


def test_gmdr_pushes_members_apart():
    rng = np.random.default_rng(1)
    model = build_model(CFG, TD3, seed=2)
    state = model.policy.state_dict()
    runs = {}
    batches = [_batch(rng, 3) for _ in range(40)]
    for kappa in (0.0, 10.0):
        ens = EnsembleTD3(3, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=kappa),
                          CFG.distance_scale)
        ens.load_members([state] * 3)
        torch.manual_seed(0)
        for batch in batches:  # the same batches and noise for both kappas
            ens.update(batch)
        probe = batches[0].observations.reshape(1, -1, CFG.obs_dim).expand(3, -1, -1)
        acts = ens.act(probe)
        runs[kappa] = float(((acts[:, None] - acts[None]) ** 2).sum(-1).mean())
    assert runs[10.0] > runs[0.0] * 1.5, runs


def test_conservative_critics_value_the_actors_actions_below_the_buffers():
    # The gap's gradient lowers Q(s, pi(s)) and raises Q(s, a): after the same batches and
    # noise, the actor's actions are worth less than the buffer's, relative to plain TD3.
    rng = np.random.default_rng(3)
    state = build_model(CFG, TD3, seed=4).policy.state_dict()
    batches = [_batch(rng, 2) for _ in range(60)]
    gaps = {}
    for weight in (0.0, 2.0):
        ens = EnsembleTD3(2, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0),
                          CFG.distance_scale, conservative=weight)
        ens.load_members([state] * 2)
        torch.manual_seed(0)
        for batch in batches:
            ens.update(batch)
        probe = batches[0]
        with torch.no_grad():
            own = ens.critic.q_values(probe.observations, ens.act(probe.observations))
            data = ens.critic.q_values(probe.observations, probe.actions)
        gaps[weight] = float((own - data).mean())
    assert gaps[2.0] < gaps[0.0] - 0.05, gaps
    with pytest.raises(ValueError, match="conservative weight must be >= 0"):
        EnsembleTD3(1, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(), CFG.distance_scale,
                    conservative=-1.0)


def test_member_count_must_match():
    ens = EnsembleTD3(2, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(), CFG.distance_scale)
    with pytest.raises(ValueError, match="expected 2 member"):
        ens.load_members([build_model(CFG, TD3).policy.state_dict()])


def _tiny_ensemble(tmp_path, members=2):
    import shutil

    from enquery.agents.ensemble.io import save_ensemble
    from enquery.agents.policy_io import LoadedPolicy

    model = build_model(CFG, TD3, seed=3)
    raw = LoadedPolicy(model, CFG, TD3, {})
    ens = EnsembleTD3(members, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(), CFG.distance_scale)
    ens.load_members([model.policy.state_dict()] * members)
    out = save_ensemble(ens, raw, tmp_path / "ens", {"note": 1}, "card", "member {member}")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    return out, shutil


def test_ensemble_folder_round_trip(tmp_path):
    from enquery.agents.ensemble.io import is_ensemble, load_ensemble

    folder, _ = _tiny_ensemble(tmp_path)
    members, config = load_ensemble(folder)
    assert is_ensemble(folder) and len(members) == 2 and config["note"] == 1
    obs = np.random.default_rng(0).uniform(0, 1, (5, CFG.obs_dim)).astype(np.float32)
    assert np.array_equal(members[0].act(obs), members[1].act(obs))
    assert (folder / "member_1" / "README.md").read_text() == "member 1"


def test_member_of_another_observation_size_is_named(tmp_path):
    import dataclasses

    from enquery.agents.ensemble.io import load_ensemble
    from enquery.agents.policy_io import save_policy
    from enquery.checkpoints import CheckpointError

    folder, shutil = _tiny_ensemble(tmp_path)
    other = dataclasses.replace(EnvConfig(), lidar_rays=18)
    shutil.rmtree(folder / "member_1")
    save_policy(build_model(other, TD3), folder / "member_1", other, TD3, "card")
    with pytest.raises(CheckpointError, match=r"member_1/config\.json: member observation size 22"):
        load_ensemble(folder)


def test_an_ensemble_that_lists_a_member_twice_is_refused(tmp_path):
    import json

    from enquery.agents.ensemble.io import load_ensemble
    from enquery.checkpoints import CheckpointError

    folder, _ = _tiny_ensemble(tmp_path)
    config = json.loads((folder / "config.json").read_text())
    config["members"] = [config["members"][0]] * 2
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"config\.json: 'members' lists \['member_0'\] more "
                                              "than once"):
        load_ensemble(folder)


def test_an_ensemble_whose_member_learned_another_env_is_refused(tmp_path):
    """A member trained for other dynamics (here twice the top speed) loads as a policy, but
    the ensemble rolls it out in its own env: refused, naming the member and the field."""
    import json

    from enquery.agents.ensemble.io import load_ensemble
    from enquery.checkpoints import CheckpointError

    folder, _ = _tiny_ensemble(tmp_path)
    member = folder / "member_1" / "config.json"
    config = json.loads(member.read_text())
    config["env"]["max_linear_velocity"] *= 2
    member.write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"member_1/config\.json: the member's env differs "
                                              r"from the ensemble's \(max_linear_velocity"):
        load_ensemble(folder)


def _tiny_raw_and_buffer(n):
    from enquery.agents.policy_io import LoadedPolicy

    rng = np.random.default_rng(0)
    td3 = TD3Config(buffer_size=10, batch_size=32, train_freq=16)
    raw = LoadedPolicy(build_model(CFG, td3, seed=5), CFG, td3, {})
    from enquery.datasets.replay_buffer import Transitions

    buffer = Transitions(
        observation=rng.uniform(0, 1, (n, CFG.obs_dim)).astype(np.float32),
        action=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        reward=rng.normal(size=n).astype(np.float32),
        next_observation=rng.uniform(0, 1, (n, CFG.obs_dim)).astype(np.float32),
        done=rng.random(n) < 0.05, timeout=np.zeros(n, dtype=bool))
    return raw, buffer


def test_train_ensemble_smoke_members_diverge():
    from enquery.agents.ensemble.train import EnsembleConfig, action_diversity, train_ensemble

    raw, buffer = _tiny_raw_and_buffer(200)
    ens, info = train_ensemble(raw, buffer, EnsembleConfig(members=3, steps=48, seed=1),
                               GMDRConfig(kappa=0.0625), progress=False)
    assert ens.n_updates == 48
    obs = torch.as_tensor(buffer.observation[:100]).expand(3, -1, -1)
    assert action_diversity(ens.act(obs).numpy()) > 0  # own envs, noise and batches
    # 3 members x 48 steps from random weights end some episodes (collisions), and every ended
    # episode is counted once under exactly one outcome.
    ended = sum(info["episodes"][k] for k in ("success", "collision", "timeout"))
    assert 1 <= ended <= 3 * 48
    assert info["config"]["steps"] == 48 and info["gmdr"]["kappa"] == 0.0625


def test_member_selection_keeps_each_members_best_snapshot():
    from enquery.agents.ensemble.selection import BestMembers, SelectionConfig, member_policy
    from enquery.agents.ensemble.train import EnsembleConfig, train_ensemble
    from enquery.evaluate.runner import evaluate_policy

    raw, buffer = _tiny_raw_and_buffer(100)
    best = BestMembers(SelectionConfig(every=16, episodes=3, seed=7), CFG)
    ens, _ = train_ensemble(raw, buffer, EnsembleConfig(members=2, steps=32, seed=1),
                            GMDRConfig(), progress=False, on_step=best)
    record = best.record()
    assert [c["step"] for c in record["curve"]] == [16, 32]
    for i in range(2):
        rates = [c["success_rate"][i] for c in record["curve"]]
        assert record["best_validation_success"][i] == max(rates)
        # Ties go to the later snapshot.
        assert record["best_step"][i] == max(16 * (k + 1) for k, r in enumerate(rates) if r == max(rates))
    best.apply(ens)
    for i in range(2):
        result, _ = evaluate_policy(member_policy(ens, i), CFG, 7, 3)
        assert result.success_rate == record["best_validation_success"][i]


def _autocast_q_with_fp32_head(critic, obs, actions):
    """The critic under torch.autocast, but its output layer outside it: in fp32, on its
    bf16-rounded weights (what the bf16 path's ``_q_head`` computes)."""
    from enquery.agents.ensemble.batched_nets import _linear

    e, n = obs.shape[:2]
    last = len(critic.weights) - 1
    with torch.autocast("cpu", dtype=torch.bfloat16):
        x = torch.cat([critic.features(obs.transpose(1, 2)), actions.transpose(1, 2)], dim=1)
        x = torch.relu(_linear(critic.weights[0], critic.biases[0], x))
        x = x.reshape(e * critic.n_critics, critic.hidden, n)
        for i in range(1, last):
            x = torch.relu(_linear(critic.weights[i], critic.biases[i], x))
    w, b = critic.weights[last], critic.biases[last]
    x = _linear(w.bfloat16().float(), b.bfloat16().float(), x.float())
    return x.reshape(e, critic.n_critics, n)


def test_bf16_copies_give_autocasts_values_bit_for_bit():
    # The bf16 path runs on bf16 copies refreshed after each step, instead of torch.autocast on
    # the fp32 masters: the same casts in another place, so the same values and gradients
    # (the critic's output layer in fp32 on both sides: a bf16 Q value is too coarse for the
    # actor's gradient).
    models = [build_model(CFG, TD3, seed=s) for s in (1, 2)]
    fast = EnsembleTD3(2, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0),
                       CFG.distance_scale, precision="bf16", optimizer="fused-adam",
                       bf16_kernels=False)  # the kernels' path: test_bf16_kernels_give_...
    ref = EnsembleTD3(2, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0), CFG.distance_scale)
    for ens in (fast, ref):
        ens.load_members([m.policy.state_dict() for m in models])
    batch = _batch(np.random.default_rng(3), 2)
    target = torch.as_tensor(np.random.default_rng(4).normal(size=(2, 16, 1)), dtype=torch.float32)
    fast.critic_loss(batch, target).sum().backward()
    assert fast._bf16 is not None
    fast._bf16[1].grads_to_master()
    q = _autocast_q_with_fp32_head(ref.critic, batch.observations, batch.actions)
    ((q - target.transpose(1, 2)) ** 2).mean(dim=2).sum(dim=1).sum().backward()
    for mine, theirs in zip(fast.critic.parameters(), ref.critic.parameters(), strict=True):
        assert theirs.grad is not None and torch.equal(mine.grad, theirs.grad)
    # and the actor's pass, on the same weights
    with torch.autocast("cpu", dtype=torch.bfloat16):
        expected = ref.actor(batch.observations).float()
    actor, _ = fast._pass_nets()
    assert torch.equal(actor(batch.observations.bfloat16()).float(), expected)


def test_stacked_evaluation_equals_one_member_at_a_time():
    from enquery.agents.ensemble.selection import member_policy
    from enquery.envs.batch import NavBatch
    from enquery.evaluate.runner import evaluate_policy, evaluate_stacked

    models = [build_model(CFG, TD3, seed=s) for s in (1, 2)]
    ens = EnsembleTD3(2, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=0.0), CFG.distance_scale)
    ens.load_members([m.policy.state_dict() for m in models])
    stacked = evaluate_stacked(lambda x: ens.act(torch.as_tensor(x)).numpy(), 2, CFG, 11, 4)
    for i, (result, trajectories) in enumerate(stacked):
        nav = NavBatch(CFG, lidar="planar")
        alone, alone_t = evaluate_policy(member_policy(ens, i), CFG, 11, 4, batch=nav)
        nav.close()
        # Equal up to float rounding: a batch of 8 robots and one of 4 take different matrix
        # kernels on some CPUs (AVX2), so sums may differ in the last bits.
        for field, value in result.to_dict().items():
            assert value == pytest.approx(alone.to_dict()[field], rel=1e-6, abs=1e-6), field
        for a, b in zip(trajectories, alone_t, strict=True):
            assert a.outcome == b.outcome and np.allclose(a.poses, b.poses, atol=1e-5)


@pytest.mark.parametrize("kappa,bc_alpha", [(0.0, 20.0), (0.5, 0.0)])
def test_bf16_kernels_give_pytorchs_updates_bit_for_bit(kappa, bc_alpha):
    # The kernels fuse Adam, Polyak and the bf16 casts into single passes; the weights, the
    # bf16 copies and the losses must be those of PyTorch's fused Adam, lerp and casts.
    models = [build_model(CFG, TD3, seed=s % 3) for s in range(10)]  # 10: tails past 16 lanes
    runs = [EnsembleTD3(10, CFG.obs_dim, CFG.polar_dim, TD3, GMDRConfig(kappa=kappa),
                        CFG.distance_scale, bc_alpha=bc_alpha, precision="bf16",
                        optimizer="fused-adam", bf16_kernels=kernels) for kernels in (True, False)]
    for ens in runs:
        ens.load_members([m.policy.state_dict() for m in models])
    assert runs[0]._kernels and not runs[1]._kernels
    rng = np.random.default_rng(5)
    for step in range(8):
        batch = _batch(rng, 10)
        noise = torch.as_tensor(rng.normal(0, 0.2, (10, 16, 2)), dtype=torch.float32)
        assert runs[0].update(batch, noise) == runs[1].update(batch, noise), step
    fast, ref = runs
    for mine, theirs in zip(fast.views, ref.views, strict=True):
        for i in range(10):
            assert torch.equal(mine[1](i), theirs[1](i)), mine[0]
    assert fast._bf16 is not None and ref._bf16 is not None
    assert fast._targets_bf16 is not None and ref._targets_bf16 is not None
    for a, b in ((fast._bf16[0].net, ref._bf16[0].net), (fast._bf16[1].net, ref._bf16[1].net),
                 *zip(fast._targets_bf16, ref._targets_bf16, strict=True)):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))
