import numpy as np
import pytest

from enquery.envs.geometry import (
    disc_box_distance,
    path_touches_itself,
    path_touches_itself_numpy,
    segment_distance,
    unicycle_step,
    wrap_angle,
)


def test_unicycle_straight_and_arc():
    x, y, th = unicycle_step(np.array([0.0]), np.array([0.0]), np.array([0.0]),
                             np.array([0.5]), np.array([0.0]), 0.2)
    assert (x[0], y[0], th[0]) == pytest.approx((0.1, 0.0, 0.0))
    # Quarter circle of radius v / omega = 1 over 1 s ends at (1, 1) facing +y.
    x, y, th = unicycle_step(np.array([0.0]), np.array([0.0]), np.array([0.0]),
                             np.array([np.pi / 2]), np.array([np.pi / 2]), 1.0)
    assert (x[0], y[0], th[0]) == pytest.approx((1.0, 1.0, np.pi / 2))


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-10, 10, 101))
    assert (a >= -np.pi).all() and (a < np.pi).all()


def test_disc_box_distance_rotated():
    # A unit square rotated by 45 deg has its corner at distance sqrt(2)/2 along x.
    d = disc_box_distance(np.array([2.0]), np.array([0.0]), 0.0, 0.0, 0.5, np.pi / 4)
    assert d[0] == pytest.approx(2.0 - np.sqrt(0.5))
    assert disc_box_distance(np.array([0.1]), np.array([0.1]), 0.0, 0.0, 0.5, 0.3)[0] == 0.0


def test_segment_distance_cross_parallel_and_apart():
    cross = segment_distance((0.0, 0.0, 1.0, 1.0), (0.0, 1.0, 1.0, 0.0))
    parallel = segment_distance((0.0, 0.0, 1.0, 0.0), (0.0, 0.5, 1.0, 0.5))
    apart = segment_distance((0.0, 0.0, 1.0, 0.0), (2.0, 0.0, 3.0, 0.0))
    assert float(cross) == 0.0
    assert float(parallel) == pytest.approx(0.5)
    assert float(apart) == pytest.approx(1.0)


def test_path_touches_itself_only_for_old_segments():
    # A square path that closes on its start after 8 points: the last segment meets segment 0.
    pts = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1], [0, -0.5]], float)
    path = np.zeros((1, 20, 2))
    path[0, : len(pts)] = pts
    assert path_touches_itself(path, np.array([len(pts)]), 4, 0.0, 1.6)[0]
    # The same crossing with too young a segment does not count.
    short = np.zeros((1, 20, 2))
    short[0, :4] = [[0, 0], [1, 0], [1, 1], [0.5, -1]]
    assert not path_touches_itself(short, np.array([4]), 4, 0.0, 2.5)[0]
    # A straight line never touches itself.
    line = np.zeros((1, 20, 2))
    line[0, :, 0] = np.arange(20) * 0.1
    assert not path_touches_itself(line, np.array([20]), 4, 0.01, 0.1)[0]


def test_the_compiled_loop_test_equals_its_numpy_reference():
    # Random walks, tight circles (every old segment near the tip) and straight lines, with
    # ragged lengths: the kernel's verdict is the vectorised reference's on every row and step.
    rng = np.random.default_rng(5)
    b, t = 48, 160
    heading = np.cumsum(rng.normal(0, 0.6, (b, t)), axis=1)
    heading[:16] = np.linspace(0, 14 * np.pi, t)[None, :] + rng.normal(0, 0.05, (16, t))
    heading[16:24] = 0.3
    step = rng.uniform(0.0, 0.1, (b, t, 1))
    path = np.cumsum(np.concatenate([np.cos(heading)[..., None], np.sin(heading)[..., None]], 2)
                     * step, axis=1)
    hits = 0
    for n in range(2, t + 1, 3):
        length = np.minimum(rng.integers(2, t + 1, b), n)
        for tol in (0.0, 0.01, 0.05):
            expected = path_touches_itself_numpy(path, length, 4, tol, 0.1)
            assert np.array_equal(path_touches_itself(path, length, 4, tol, 0.1), expected)
            hits += int(expected.sum())
    assert hits > 100  # the cases include many loops, not only open paths
