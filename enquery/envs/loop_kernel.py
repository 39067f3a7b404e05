"""The loop test's compiled kernel: :func:`enquery.envs.geometry.path_touches_itself` per robot,
the same float operations as its numpy reference (tested to agree), with an early exit at the
first touching segment. Numba compiles it on first use (cached on disk)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(inline="always")
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx = bx - ax
    dy = by - ay
    length2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / (length2 if length2 > 0 else 1.0)
    if length2 <= 0:
        t = 0.0
    t = min(max(t, 0.0), 1.0)
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


@numba.njit(inline="always")
def _segments(ax: float, ay: float, bx: float, by: float,
              cx: float, cy: float, dx: float, dy: float) -> float:
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(min(_point_segment(ax, ay, cx, cy, dx, dy), _point_segment(bx, by, cx, cy, dx, dy)),
               min(_point_segment(cx, cy, ax, ay, bx, by), _point_segment(dx, dy, ax, ay, bx, by)))


@numba.njit(cache=True, boundscheck=False, nogil=True)
def touches(path: np.ndarray, length: np.ndarray, min_age: int, tolerance: float,
            reach2: float, out: np.ndarray) -> None:
    """out[b] = whether path b's newest segment comes within ``tolerance`` of one older than
    ``min_age`` steps; ``reach2`` is the squared prefilter radius around the tip."""
    for r in range(path.shape[0]):
        n = length[r]
        last_old = n - 2 - min_age
        if last_old < 1:
            continue
        tx, ty = path[r, n - 1, 0], path[r, n - 1, 1]
        px, py = path[r, n - 2, 0], path[r, n - 2, 1]
        near_prev = (path[r, 0, 0] - tx) ** 2 + (path[r, 0, 1] - ty) ** 2 <= reach2
        for j in range(1, last_old + 1):
            near = (path[r, j, 0] - tx) ** 2 + (path[r, j, 1] - ty) ** 2 <= reach2
            if near or near_prev:
                d = _segments(px, py, tx, ty, path[r, j - 1, 0], path[r, j - 1, 1],
                              path[r, j, 0], path[r, j, 1])
                if d <= tolerance:
                    out[r] = True
                    break
            near_prev = near
