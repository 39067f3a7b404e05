"""A second lidar backend: exact 2D ray casting against the scene's cubes and human in numpy.

The lidar plane (height 0.25 m) cuts every cube (edge >= 0.5 m, standing on the floor) in its
square footprint and the human's cylinder in a circle, so planar ray casting is exact; it agrees
with pybullet's ``rayTestBatch`` to float precision (tested). pybullet stays the reference and
the default; this backend serves jobs that cast millions of rays in one scene (stream plots),
where pybullet's ~1 us per ray is the floor.
"""

from __future__ import annotations

import math

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene


def ray_offsets(config: EnvConfig) -> np.ndarray:
    """Ray angles relative to the heading: ray 0 points backwards, rays go anticlockwise."""
    n = config.lidar_raw_rays
    return np.arange(n) * (2 * math.pi / n) - math.pi


def planar_lidar(scene: Scene, config: EnvConfig, x: np.ndarray, y: np.ndarray,
                 heading: np.ndarray) -> np.ndarray:
    """Ranges in metres (N, raw_rays) for robots at (x, y, heading) in ``scene``."""
    boxes = np.array([[o.x, o.y, o.half_size, o.yaw] for o in scene.obstacles],
                     dtype=float).reshape(1, -1, 4)
    n = len(x)
    return planar_lidar_boxes(np.broadcast_to(boxes, (n, *boxes.shape[1:])),
                              np.broadcast_to(np.asarray(scene.human, dtype=float), (n, 2)),
                              config, x, y, heading)


def planar_lidar_boxes(boxes: np.ndarray, human: np.ndarray, config: EnvConfig, x: np.ndarray,
                       y: np.ndarray, heading: np.ndarray, chunk: int = 256) -> np.ndarray:
    """The planar lidar for robots in different rooms at once: robot i sees the cubes
    ``boxes[i]`` (K, 4: x, y, half size, yaw; padding boxes far away with zero size never hit)
    and a human at ``human[i]``. Vectorised over robots, rays and cubes (in chunks of robots),
    so 1,000 robots in 100 rooms cost a few array passes instead of a loop over rooms."""
    n = len(x)
    out = np.empty((n, config.lidar_raw_rays))
    offsets = ray_offsets(config)
    for lo in range(0, n, chunk):
        sl = slice(lo, min(lo + chunk, n))
        out[sl] = _boxes_chunk(boxes[sl], human[sl], config, x[sl], y[sl], heading[sl], offsets)
    return out


def _boxes_chunk(boxes: np.ndarray, human: np.ndarray, config: EnvConfig, x: np.ndarray,
                 y: np.ndarray, heading: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    # One cube at a time over contiguous (N, R) arrays: 3x faster than broadcasting to
    # (N, R, K) and reducing over the short cube axis, with the same float64 results.
    angles = heading[:, None] + offsets[None, :]  # (N, R)
    dx, dy = np.cos(angles), np.sin(angles)
    best = np.full(angles.shape, float(config.lidar_range))
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(boxes.shape[1]):
            bx, by, half, yaw = (boxes[:, k, i] for i in range(4))  # (N,)
            c, s = np.cos(yaw), np.sin(yaw)
            ox, oy = x - bx, y - by
            # Slab test in the cube's frame: the ray's position p and direction d per axis.
            t_near = t_far = None
            for p, d in ((c * ox + s * oy, c[:, None] * dx + s[:, None] * dy),
                         (c * oy - s * ox, c[:, None] * dy - s[:, None] * dx)):
                inv = 1.0 / d
                t1, t2 = (-half - p)[:, None] * inv, (half - p)[:, None] * inv
                parallel = d == 0
                if parallel.any():  # a ray along a face: inside the slab or never in it
                    inside = (np.abs(p) <= half)[:, None]
                    t1 = np.where(parallel, np.where(inside, -np.inf, np.inf), t1)
                    t2 = np.where(parallel, np.where(inside, np.inf, -np.inf), t2)
                lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
                t_near = lo if t_near is None else np.maximum(t_near, lo, out=lo)
                t_far = hi if t_far is None else np.minimum(t_far, hi, out=hi)
            assert t_near is not None and t_far is not None
            hit = (t_far >= t_near) & (t_far >= 0)
            np.minimum(best, np.where(hit, np.maximum(t_near, 0.0), np.inf), out=best)
    hx, hy = (x - human[:, 0])[:, None], (y - human[:, 1])[:, None]
    b = dx * hx + dy * hy
    disc = b * b - (hx * hx + hy * hy - config.human_radius**2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0) & (t >= 0)
    return np.where(hit, np.minimum(best, t), best)
