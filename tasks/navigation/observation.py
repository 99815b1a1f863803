"""The navigation observation: the robot's sensor block, then one pseudo-lidar block per object kind.

:class:`Observer` maps ``sensordata`` to the sensor block once at construction (raw copies, a height, (sin,
cos) of hinge angles, rotation matrices of quaternions, tasks.navigation.robots) and groups every
lidar-visible object's geom by kind, in observation order, for :func:`tasks.navigation.lidar.pseudo_lidar`.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import spaces

from tasks.navigation.levels import TaskSpec
from tasks.navigation.lidar import LidarIndex
from tasks.navigation.robots import Robot
from tasks.navigation.world import World

__all__ = ["Observer"]


class Observer:
    """Builds the observation of one world from its MjData.

    Args:
        robot, task, world: what the environment was built from.
        data: the environment's MjData.
        num_bins: lidar bins per object kind.

    Attributes:
        obs_slices: name -> slice of the flat observation (sensor names, then ``<kind>_lidar``).
        obs_dim: length of the observation.
        observation_space: float64 Box; lidar entries in [0, 1], sensors unbounded.
        lidar_rows: kind -> rows of that kind's objects in ``rel`` (see :meth:`rel_from`).
        lidar_start: index of the first lidar entry (the sensor block's length).
        rel_buffer: the (N, 3) array :meth:`rel_from` fills and returns.
    """

    def __init__(self, robot: Robot, task: TaskSpec, world: World, data: mujoco.MjData, num_bins: int) -> None:
        m = world.model
        self.task = task
        self._sensordata, self._xmat, self._geom_xpos = data.sensordata, data.xmat, data.geom_xpos
        self._agent_body = world.agent_body
        self._mat = data.xmat[world.agent_body].reshape(3, 3)  # a view: the agent's rotation, always current
        if not np.shares_memory(self._mat, data.xmat):  # pragma: no cover - xmat rows are contiguous
            raise AssertionError("the agent's xmat is not a view into MjData")
        self._max_dist = task.lidar_max_dist
        # Sensor block: obs[dst] = sensordata[src] for raw entries, plus sin/cos and quaternion blocks.
        src, dst, sin_src, sin_dst, quats = [], [], [], [], []
        slices: dict[str, slice] = {}
        k = 0
        for b in robot.blocks:
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, b.name)
            adr = int(m.sensor_adr[sid])
            if b.kind == "raw":
                src += list(range(adr, adr + b.obs_dim))
                dst += list(range(k, k + b.obs_dim))
            elif b.kind == "z":
                src.append(adr + 2)
                dst.append(k)
            elif b.kind == "sincos":
                sin_src.append(adr)
                sin_dst.append(k)
            elif b.kind == "quatmat":
                quats.append((adr, k))
            slices[b.name] = slice(k, k + b.obs_dim)
            k += b.obs_dim
        self._sens_src, self._sens_dst = np.array(src, np.intp), np.array(dst, np.intp)
        # Point: obs[:12] = sensordata[:12], one slice copy
        self._sens_contiguous = src == dst == list(range(k)) and not sin_src and not quats
        self._sin_src, self._sin_dst = np.array(sin_src, np.intp), np.array(sin_dst, np.intp)
        self._quats = quats
        self._quat_buf = np.zeros(9)
        self._sensor_dim = k

        # Lidar: every lidar-visible object's geom, grouped by kind in observation order; positions are
        # data.geom_xpos[lidar_geoms].
        kinds = task.lidar_kinds
        groups = [world.geoms[kk] for kk in kinds]
        self.lidar_geoms = np.concatenate(groups).astype(np.intp) if groups else np.zeros(0, np.intp)
        self._lidar_index = LidarIndex([len(g) for g in groups], num_bins)
        self.lidar_rows: dict[str, slice] = {}
        r = 0
        for kk, g in zip(kinds, groups, strict=True):
            self.lidar_rows[kk] = slice(r, r + len(g))
            r += len(g)
            slices[f"{kk}_lidar"] = slice(k, k + num_bins)
            k += num_bins
        self.lidar_start = self._sensor_dim
        self.obs_slices = slices
        self.obs_dim = k
        # Per-step buffers and views, made once: the agent-to-object vectors (rel_from's result) and the
        # agent's position repeated once per object, flat (a flat subtract is cheaper than a broadcast one).
        n_obj = len(self.lidar_geoms)
        self._rel = self.rel_buffer = np.empty((n_obj, 3))
        self._rel_flat, self._rel_z = self._rel.reshape(-1), self._rel[:, 2]
        if n_obj and not np.shares_memory(self._rel_flat, self._rel):  # pragma: no cover
            raise AssertionError("a flat view of the rel buffer is a copy")
        self._rep3 = np.tile(np.arange(3, dtype=np.intp), n_obj)
        self._agent_rep = np.empty(3 * n_obj)
        self._sens_head = data.sensordata[: self._sensor_dim]
        self._mat2 = self._mat[:, :2]  # a view: the rotation's first two columns
        self._lidar_fill = self._lidar_index.fill
        low = np.full(k, -np.inf)
        high = np.full(k, np.inf)
        low[self.lidar_start :], high[self.lidar_start :] = 0.0, 1.0
        self.observation_space = spaces.Box(low=low, high=high, dtype=np.float64)

    def rel_from(self, agent: np.ndarray) -> np.ndarray:
        """(N, 3) vectors from the agent at ``agent`` (3,) to each lidar object, the object's z taken as 0.

        The result is a buffer of this Observer, overwritten by the next call (copy it to keep it).
        """
        rel = self._rel
        self._geom_xpos.take(self.lidar_geoms, 0, rel, "clip")  # indices valid: "clip" only skips a buffer
        agent.take(self._rep3, 0, self._agent_rep, "clip")
        np.subtract(self._rel_flat, self._agent_rep, self._rel_flat)  # = p - a, row by row
        self._rel_z.fill(-agent[2])
        return rel

    def observe(self, rel: np.ndarray) -> np.ndarray:
        """The observation (obs_dim,) for the current sensors and the agent-to-object vectors ``rel``."""
        obs = np.zeros(self.obs_dim)
        k = self._sensor_dim
        if self._sens_contiguous:
            obs[:k] = self._sens_head
        else:
            sd = self._sensordata
            obs[self._sens_dst] = sd[self._sens_src]
            if self._sin_src.size:
                th = sd[self._sin_src]
                obs[self._sin_dst] = np.sin(th)
                obs[self._sin_dst + 1] = np.cos(th)
            for adr, j in self._quats:
                mujoco.mju_quat2Mat(self._quat_buf, sd[adr : adr + 4])
                obs[j : j + 9] = self._quat_buf
        if self._lidar_index.num_objects:
            self._lidar_fill(rel, self._mat2, self._max_dist, obs[k:])
        return obs
