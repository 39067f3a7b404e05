"""Vectorised plane geometry for the simulator: unicycle motion, contact and loop tests.

Everything works on numpy arrays of any broadcastable shape, so one call serves one robot or a
thousand; the simulator never loops over robots in Python.
"""

from __future__ import annotations

import numpy as np

FloatArray = np.ndarray


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Map angles to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def unicycle_step(
    x: FloatArray, y: FloatArray, theta: FloatArray, v: FloatArray, omega: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact integration of a kinematic unicycle over ``dt`` with constant (v, omega)."""
    new_theta = theta + omega * dt
    turning = np.abs(omega) > 1e-9
    safe_omega = np.where(turning, omega, 1.0)
    arc_x = v / safe_omega * (np.sin(new_theta) - np.sin(theta))
    arc_y = -v / safe_omega * (np.cos(new_theta) - np.cos(theta))
    straight_x = v * dt * np.cos(theta)
    straight_y = v * dt * np.sin(theta)
    nx = x + np.where(turning, arc_x, straight_x)
    ny = y + np.where(turning, arc_y, straight_y)
    return nx, ny, wrap_angle(new_theta)


def disc_box_distance(
    px: FloatArray, py: FloatArray, bx: FloatArray, by: FloatArray, half: FloatArray, yaw: FloatArray
) -> FloatArray:
    """Distance from points (px, py) to the nearest point of squares (centre, half edge, yaw).

    Zero inside the square. Arguments broadcast, e.g. points (B, 1) against boxes (B, K).
    """
    dx = px - bx
    dy = py - by
    c = np.cos(yaw)
    s = np.sin(yaw)
    lx = c * dx + s * dy  # point in the box frame
    ly = -s * dx + c * dy
    ex = np.maximum(np.abs(lx) - half, 0.0)
    ey = np.maximum(np.abs(ly) - half, 0.0)
    return np.hypot(ex, ey)


def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return ax * by - ay * bx


def point_segment_distance(
    px: FloatArray, py: FloatArray, ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray
) -> FloatArray:
    """Distance from points to closed segments [a, b] (degenerate segments are points)."""
    dx = bx - ax
    dy = by - ay
    length2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.where(length2 > 0, t, 0.0), 0.0, 1.0)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy))


def segment_distance(
    p: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    q: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
) -> FloatArray:
    """Minimum distance between closed segments p = (ax, ay, bx, by) and q; 0 where they cross."""
    ax, ay, bx, by = p
    cx, cy, dx, dy = q
    d1 = _cross(bx - ax, by - ay, cx - ax, cy - ay)
    d2 = _cross(bx - ax, by - ay, dx - ax, dy - ay)
    d3 = _cross(dx - cx, dy - cy, ax - cx, ay - cy)
    d4 = _cross(dx - cx, dy - cy, bx - cx, by - cy)
    proper = (d1 * d2 < 0) & (d3 * d4 < 0)
    ends = np.minimum(
        np.minimum(point_segment_distance(ax, ay, cx, cy, dx, dy),
                   point_segment_distance(bx, by, cx, cy, dx, dy)),
        np.minimum(point_segment_distance(cx, cy, ax, ay, bx, by),
                   point_segment_distance(dx, dy, ax, ay, bx, by)),
    )
    return np.where(proper, 0.0, ends)


def path_touches_itself(
    path: FloatArray, length: FloatArray, min_age: int, tolerance: float, max_step: float
) -> FloatArray:
    """Whether each path's newest segment comes within ``tolerance`` of a segment older than
    ``min_age`` steps.

    ``path`` is (B, T, 2) with ``length[b]`` valid points per row (length >= 2 for a newest
    segment to exist); ``max_step`` bounds a segment's length and prunes far segments cheaply.
    Runs as one compiled loop (:mod:`enquery.envs.loop_kernel`): the test is O(T) per robot
    and step, and a robot that lingers for 500 steps made the vectorised form
    (:func:`path_touches_itself_numpy`, the reference it equals) 70 % of a validation rollout.
    """
    from enquery.envs.loop_kernel import touches

    out = np.zeros(path.shape[0], dtype=bool)
    reach = (2 * max_step + tolerance + 1e-9) * (1 + 1e-9)
    touches(np.ascontiguousarray(path, dtype=np.float64), np.asarray(length, dtype=np.int64),
            int(min_age), float(tolerance), reach * reach, out)
    return out


def path_touches_itself_numpy(
    path: FloatArray, length: FloatArray, min_age: int, tolerance: float, max_step: float
) -> FloatArray:
    """:func:`path_touches_itself` in vectorised numpy (the reference of its kernel)."""
    batch, horizon, _ = path.shape
    out = np.zeros(batch, dtype=bool)
    # Newest segment k = length-2 runs from point length-2 to length-1; old segments j run from
    # point j to j+1 and qualify when j <= k - min_age - 1, i.e. j + 1 <= length - 2 - min_age.
    last_old = length - 2 - min_age  # index of the end point of the youngest qualifying segment
    rows = np.flatnonzero(last_old >= 1)
    if rows.size == 0:
        return out
    tip = path[rows, length[rows] - 1]
    prev = path[rows, length[rows] - 2]
    # Only the points up to the youngest qualifying end point matter: the rest of the horizon
    # is never read (early in an episode that is most of it).
    cols = min(horizon, int(last_old[rows].max()) + 1)
    idx = np.arange(cols)
    valid_end = (idx[None, :] >= 1) & (idx[None, :] <= last_old[rows, None])
    # A qualifying segment can only touch if one of its end points is this close to the tip
    # (a conservative prefilter on squared distances; the exact test below decides).
    reach = (2 * max_step + tolerance + 1e-9) * (1 + 1e-9)
    old = path[rows, :cols]
    near = ((old[..., 0] - tip[:, None, 0]) ** 2 + (old[..., 1] - tip[:, None, 1]) ** 2
            <= reach * reach)
    candidate = valid_end & (near | np.roll(near, 1, axis=1))
    r_idx, j_end = np.nonzero(candidate)
    if r_idx.size == 0:
        return out
    a = path[rows[r_idx], j_end - 1]
    b = path[rows[r_idx], j_end]
    dist = segment_distance(
        (prev[r_idx, 0], prev[r_idx, 1], tip[r_idx, 0], tip[r_idx, 1]),
        (a[:, 0], a[:, 1], b[:, 0], b[:, 1]),
    )
    hit = np.zeros(rows.size, dtype=bool)
    np.logical_or.at(hit, r_idx, dist <= tolerance)
    out[rows] = hit
    return out


def polar(dx: FloatArray, dy: FloatArray, heading: FloatArray) -> tuple[FloatArray, FloatArray]:
    """World offset (dx, dy) seen from a robot with ``heading``: (distance, bearing in [-pi, pi))."""
    return np.hypot(dx, dy), wrap_angle(np.arctan2(dy, dx) - heading)
