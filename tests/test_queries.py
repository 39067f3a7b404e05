import math

import numpy as np
import pytest

from enquery.datasets.pool import write_pool
from enquery.datasets.replay_buffer import DatasetError
from enquery.envs import Scene, evaluation_scenes
from enquery.queries.dataset import read_labels, read_queries, write_labels, write_queries
from enquery.queries.ensemble import ensemble_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController
from enquery.teachers import BPrefTeacher, Oracle, ScriptedTeacher


def _drivers():
    # Two scripted drivers that differ: one swerves from obstacles earlier than the other.
    return [GoToGoalController(avoid_distance=1.0), GoToGoalController(avoid_distance=1.6, gain=1.2)]


def test_ensemble_queries_pair_usable_trajectories_of_one_scene(rng):
    scenes = evaluation_scenes(1, 6)
    pool, pairs = ensemble_queries(_drivers(), scenes, None, rng)  # type: ignore[arg-type]
    assert len(pool) == 12 and pairs
    for p in pairs:
        a, b = pool[p.a.episode], pool[p.b.episode]
        assert a.scene == b.scene and p.a.episode // 2 == p.b.episode // 2
        assert a.outcome != "collision" and not a.self_intersects
        assert (p.a.start, p.a.stop) == (0, len(a))


def test_segment_queries_are_uniform_k_step_windows(rng):
    pool = rollout(GoToGoalController(), evaluation_scenes(2, 5))
    pairs = segment_queries(pool, 300, 20, rng)
    assert all(p.a.length == 20 and p.b.length == 20 for p in pairs)
    assert all(p.a.stop <= len(pool[p.a.episode]) for p in pairs)
    # Episodes are drawn in proportion to their number of windows.
    counts = np.bincount([p.a.episode for p in pairs], minlength=len(pool))
    windows = np.array([len(t) - 19 for t in pool], dtype=float)
    expected = 300 * windows / windows.sum()
    assert np.abs(counts - expected).max() < 5 * np.sqrt(expected.max())
    with pytest.raises(ValueError, match="need at least 2"):
        segment_queries(pool[:1], 3, 10_000, rng)


def test_oracle_and_scripted_teachers(rng):
    base = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (3.0, 0.0))
    near = base.with_start(0.0, 0.8, 0.0)
    far = base.with_start(0.0, 2.5, 0.0)
    straight = lambda o: np.tile([1.0, 0.0], (len(o), 1))  # noqa: E731
    a, b = rollout(straight, [near, far], max_steps=30)
    assert Oracle()(a, b, rng) == 0.0 and Oracle()(b, a, rng) == 1.0 and Oracle()(a, a, rng) == 0.5
    # Both drive past the human at y > 0, i.e. on its left: the human is on their right.
    assert ScriptedTeacher("pass-left")(a, b, rng) in (0.0, 1.0)
    assert ScriptedTeacher("pass-right")(a, b, rng) == 1.0 - ScriptedTeacher("pass-left")(a, b, rng)
    assert BPrefTeacher()(a, b, rng) == 0.0
    assert BPrefTeacher(skip_threshold=1e9)(a, b, rng) is None
    assert BPrefTeacher(equal_threshold=1e9)(a, b, rng) == 0.5
    flips = [BPrefTeacher(mistake=0.3)(a, b, np.random.default_rng(i)) for i in range(400)]
    assert 0.2 < np.mean(flips) < 0.4


def test_query_and_label_datasets_reference_each_other(tmp_path, rng):
    pool = rollout(GoToGoalController(), evaluation_scenes(3, 4), max_steps=60)
    pool_v = write_pool(tmp_path / "pool", pool)
    pairs = segment_queries(pool, 10, 20, rng)
    qv = write_queries(tmp_path / "queries", pool_v, pairs, method="bl")
    qs = read_queries(tmp_path / "queries")
    assert qs.pairs == pairs and qs.pool_version.name == "v0001"
    oracle = Oracle()
    labels = {p.query_id: oracle(qs.segment(p.a), qs.segment(p.b), rng) for p in qs.pairs}
    write_labels(tmp_path / "labels", qs, labels, teacher="oracle")
    prefs = read_labels(tmp_path / "labels")
    assert prefs.preferences == labels
    seg_a, _, pref = prefs.pairs()[0]
    assert len(seg_a) == 20 and pref == labels[0]
    # A new pool version does not silently replace the one the queries were made on.
    write_pool(tmp_path / "pool", pool[:2])
    assert read_queries(tmp_path / "queries").pool_version.name == "v0001"
    # Labels for queries that do not exist are refused before anything is written.
    with pytest.raises(DatasetError, match="labels for queries"):
        write_labels(tmp_path / "labels2", qs, {999: 1.0}, teacher="oracle")
    assert not (tmp_path / "labels2" / "versions").exists() or not any(
        (tmp_path / "labels2" / "versions").iterdir())
    # A query that points past the pool is reported with the file.
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(qv.file("queries.parquet")).to_pydict()
    table["a_episode"][0] = 50
    bad = write_queries(tmp_path / "bad", pool_v, pairs, method="bl")
    pq.write_table(pa.table(table), bad.file("queries.parquet"))
    with pytest.raises(DatasetError, match=r"bytes, the manifest says|references episode 50"):
        read_queries(tmp_path / "bad")


def test_every_named_teacher_labels_by_its_own_feature(rng):
    """Each name in TEACHERS builds a teacher that answers a clear pair the way its feature says
    (closer / farther from the human, shorter, smoother, side of passing)."""
    from enquery.teachers.simulated import HELD_OUT_TEACHERS, TEACHERS, make_teacher

    base = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (3.0, 0.0))
    near, far = base.with_start(0.0, 0.8, 0.0), base.with_start(0.0, 2.5, 0.0)
    straight = lambda o: np.tile([1.0, 0.0], (len(o), 1))  # noqa: E731
    weave = lambda o: np.tile([1.0, 0.9], (len(o), 1)) * np.where(  # noqa: E731
        np.arange(len(o))[:, None] % 2, [1, -1], [1, 1])
    a, b = rollout(straight, [near, far], max_steps=30)
    smooth, wavy = rollout(straight, [far], max_steps=20)[0], rollout(weave, [far], max_steps=20)[0]
    # Labels: 1 prefers A, 0 prefers B, 0.5 equal, None skip.
    expected_far = {"oracle", "bpref-oracle", "bpref-myopic", "bpref-equal", "bpref-mistake"}
    for name in sorted(set(TEACHERS) - set(HELD_OUT_TEACHERS)):  # those: the test below
        teacher = make_teacher(name)
        answer = teacher(a, b, np.random.default_rng(0))
        if name in expected_far:
            assert answer == 0.0, name  # b passes the human farther away
        elif name == "smoother-path":
            assert teacher(smooth, wavy, rng) == 1.0 and teacher(wavy, smooth, rng) == 0.0
        elif name == "shorter-path":
            short = rollout(straight, [far], max_steps=10)[0]
            assert teacher(short, smooth, rng) == 1.0 and teacher(smooth, short, rng) == 0.0
        elif name == "bpref-skip":
            assert answer in (None, 0.0), name
        else:
            assert answer in (0.0, 1.0), name
    with pytest.raises(ValueError, match="unknown teacher 'nobody'"):
        make_teacher("nobody")


def test_the_held_out_teachers_label_hand_made_pairs_by_their_own_statistic(rng):
    """The preferences held out of the panel: sooner arrival (any arrival above any failure),
    gentle speed (no stop-and-go), not driving at the human, and the 2 m berth against path."""
    from enquery.experiments.panel_config import PANEL
    from enquery.teachers.simulated import HELD_OUT_TEACHERS, TEACHERS, make_teacher

    assert set(HELD_OUT_TEACHERS) <= set(TEACHERS) and not set(HELD_OUT_TEACHERS) & set(PANEL)
    scene = Scene((0.0, 0.0, 0.0), (3.0, 0.0), (0.0, 3.0))
    steady = lambda o: np.tile([1.0, 0.0], (len(o), 1))  # noqa: E731
    calls = iter(range(10_000))
    stop_go = lambda o: np.tile([1.0 if next(calls) % 2 else -1.0, 0.0], (len(o), 1))  # noqa: E731
    fast, = rollout(steady, [scene], max_steps=60)
    jerky, = rollout(stop_go, [scene], max_steps=60)
    assert fast.outcome == "success" and len(fast) < len(jerky)
    sooner, gentle = make_teacher("sooner-arrival"), make_teacher("gentle-speed")
    assert sooner(fast, jerky, rng) == 1.0 and sooner(jerky, fast, rng) == 0.0
    short_fail, = rollout(steady, [scene], max_steps=3)  # stops short: ranks below any arrival
    assert short_fail.outcome != "success" and sooner(short_fail, jerky, rng) == 0.0
    assert gentle(fast, jerky, rng) == 1.0 and gentle(jerky, fast, rng) == 0.0
    # Towards the human at (0, 2.2) against away from it.
    towards, = rollout(steady, [Scene((0.0, 0.0, math.pi / 2), (3.0, 0.0), (0.0, 2.2))], max_steps=6)
    away, = rollout(steady, [Scene((0.0, 0.0, -math.pi / 2), (3.0, 0.0), (0.0, 2.2))], max_steps=6)
    assert make_teacher("not-towards-human")(away, towards, rng) == 1.0
    polite = make_teacher("polite-and-efficient")
    assert polite(away, towards, rng) == 1.0  # same path, farther from the human
    # Beyond a 2 m berth only the path counts: the shorter of two arrivals far from the human.
    short_way, = rollout(steady, [Scene((0.0, 0.0, 0.0), (3.0, 0.0), (0.0, -10.0))], max_steps=60)
    long_way, = rollout(steady, [Scene((0.0, 0.0, 0.0), (6.0, 0.0), (0.0, -10.0))], max_steps=60)
    assert polite(short_way, long_way, rng) == 1.0 and polite(long_way, short_way, rng) == 0.0
