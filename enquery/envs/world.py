"""The pybullet worlds of scenes, and the 2D lidar.

Every scene's static bodies (the human as a cylinder, the cubes) are built in a headless (DIRECT)
pybullet client at the scene's own coordinates. Connecting a client is slow (tens of ms), so a
client holds a few scenes on top of each other, each in its own collision-filter group; a
scene's rays carry that group as their mask and see only its bodies. Since coordinates are never
shifted, a scene gives bit-identical ranges whichever client or slot it lives in.

The robot is kinematic and casts rays from its centre; it has no body of its own, so many robots
can share a scene without seeing each other (batched rollouts and the stream plot rely on this).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from types import ModuleType

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Obstacle, Scene


def _quiet_import_pybullet() -> ModuleType:
    """pybullet writes its build banner to stderr when imported (on every command); the
    banner alone is silenced, by pointing file descriptor 2 at /dev/null for the import."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
        import pybullet as module
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return module


pybullet = _quiet_import_pybullet()

# pybullet silently drops rays past 16383 in one rayTestBatch call; stay well below.
_RAY_CHUNK = 8192
# Rays test every body of a client before filtering, so packing many scenes per client slows them
# (measured: 1.8 s per 6000 robot-steps at 1 scene per client, 2.3 s at 2, 17 s at 30), while each
# connect costs tens of ms. Two per client halves the connects for a small ray cost.
_SLOTS_PER_CLIENT = 2
_FLOOR_GROUP = 1 << 30

RoomKey = tuple[tuple[float, float], tuple[Obstacle, ...]]


def room_key(scene: Scene) -> RoomKey:
    """What the lidar sees of a scene: robots with other starts or goals share the room."""
    return scene.human, scene.obstacles


class Room:
    """One scene's bodies in a pybullet client, and the rays that see only them."""

    def __init__(self, scene: Scene, config: EnvConfig, client: int, slot: int) -> None:
        self.config = config
        self.client = client
        self.slot = slot
        self.mask = 1 << slot
        self.body_ids: list[int] = []
        self._build(scene)
        offsets = np.arange(config.lidar_raw_rays) * (2 * math.pi / config.lidar_raw_rays)
        self._ray_offsets = offsets - math.pi  # ray 0 points backwards, rays go anticlockwise

    def _add(self, shape: int, position: list[float], yaw: float = 0.0) -> None:
        orientation = pybullet.getQuaternionFromEuler([0.0, 0.0, yaw])
        body = pybullet.createMultiBody(0, shape, basePosition=position,
                                        baseOrientation=orientation, physicsClientId=self.client)
        # Group = this room's bit (what rays filter on); mask = all, so the ray's own default
        # group always passes the reverse test.
        pybullet.setCollisionFilterGroupMask(body, -1, self.mask, -1, physicsClientId=self.client)
        self.body_ids.append(body)

    def _build(self, scene: Scene) -> None:
        cid, cfg = self.client, self.config
        human = pybullet.createCollisionShape(
            pybullet.GEOM_CYLINDER, radius=cfg.human_radius, height=cfg.human_height,
            physicsClientId=cid,
        )
        self._add(human, [scene.human[0], scene.human[1], cfg.human_height / 2])
        for o in scene.obstacles:
            box = pybullet.createCollisionShape(
                pybullet.GEOM_BOX, halfExtents=[o.half_size] * 3, physicsClientId=cid
            )
            self._add(box, [o.x, o.y, o.half_size], o.yaw)

    def raw_lidar(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Ranges in metres of every raw ray for robots at (x, y, heading): shape (N, raw_rays)."""
        cfg = self.config
        rays = cfg.lidar_raw_rays
        angles = heading[:, None] + self._ray_offsets[None, :]
        count = x.shape[0] * rays
        starts = np.empty((count, 3))
        starts[:, 0] = np.repeat(x, rays)
        starts[:, 1] = np.repeat(y, rays)
        starts[:, 2] = cfg.lidar_height
        ends = starts.copy()
        ends[:, 0] += cfg.lidar_range * np.cos(angles).ravel()
        ends[:, 1] += cfg.lidar_range * np.sin(angles).ravel()
        fractions = np.empty(count)
        for lo in range(0, count, _RAY_CHUNK):
            hi = min(lo + _RAY_CHUNK, count)
            hits = pybullet.rayTestBatch(starts[lo:hi], ends[lo:hi], physicsClientId=self.client,
                                         collisionFilterMask=self.mask)
            if len(hits) != hi - lo:
                raise RuntimeError(f"pybullet returned {len(hits)} ray results for {hi - lo} rays")
            fractions[lo:hi] = np.fromiter((h[2] for h in hits), dtype=float, count=hi - lo)
        return fractions.reshape(x.shape[0], rays) * cfg.lidar_range

    def remove(self) -> None:
        for body in self.body_ids:
            pybullet.removeBody(body, physicsClientId=self.client)
        self.body_ids.clear()


class WorldPool:
    """pybullet clients and the scene rooms built in them, reused across resets."""

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        self.clients: list[int] = []
        self.free: dict[int, list[int]] = {}
        self.rooms: dict[RoomKey, Room] = {}

    def _connect(self) -> int:
        client = pybullet.connect(pybullet.DIRECT)
        plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
        floor = pybullet.createMultiBody(0, plane, physicsClientId=client)
        pybullet.setCollisionFilterGroupMask(floor, -1, _FLOOR_GROUP, -1, physicsClientId=client)
        self.clients.append(client)
        self.free[client] = list(range(_SLOTS_PER_CLIENT - 1, -1, -1))
        return client

    def room(self, scene: Scene) -> Room:
        key = room_key(scene)
        found = self.rooms.get(key)
        if found is not None:
            return found
        client = next((c for c in self.clients if self.free[c]), None)
        if client is None:
            client = self._connect()
        room = Room(scene, self.config, client, self.free[client].pop())
        self.rooms[key] = room
        return room

    def retain(self, keys: set[RoomKey]) -> None:
        """Remove every room whose key is not in ``keys``, freeing its slot."""
        for key in [k for k in self.rooms if k not in keys]:
            room = self.rooms.pop(key)
            room.remove()
            self.free[room.client].append(room.slot)

    def close(self) -> None:
        for client in self.clients:
            with contextlib.suppress(Exception):  # already gone, e.g. at interpreter shutdown
                pybullet.disconnect(client)
        self.clients.clear()
        self.free.clear()
        self.rooms.clear()

    def __del__(self) -> None:
        self.close()


def min_pool(raw: np.ndarray, bins: int) -> np.ndarray:
    """Min-pool (N, R) ray ranges into (N, bins) consecutive groups."""
    n, r = raw.shape
    return raw.reshape(n, bins, r // bins).min(axis=2)
