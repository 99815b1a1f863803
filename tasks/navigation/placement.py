"""Where the agent and the objects are: writing a layout into the model and data, and the gremlins' motion.

:class:`Placer` knows, for each object kind, how it is held (tasks.navigation.objects): fixed objects are
world-body geoms moved through ``model.geom_pos``; free objects (vases, push box, gremlin boxes) through
their free joint's ``qpos``; gremlin targets are mocap bodies moving on a circle of radius
``task.gremlin_travel`` about their home, ``home + travel * (sin t, cos t)`` at sim time t (1 rad/s, all in
phase, as in Safety-Gymnasium). Positions in metres, angles in radians.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tasks.navigation.layout import Placement
from tasks.navigation.levels import TaskSpec
from tasks.navigation.robots import Robot
from tasks.navigation.world import World

__all__ = ["Placer", "yaw_quat", "UNPLACED_KINDS"]

UNPLACED_KINDS = ("circle", "sigwalls")  # visual marks at fixed spots: no placement, never moved


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(n,) yaw angles (rad) -> (n, 4) MuJoCo quaternions (w, x, y, z) about +z."""
    half = 0.5 * np.asarray(yaw, dtype=np.float64)
    q = np.zeros((half.size, 4))
    q[:, 0] = np.cos(half)
    q[:, 3] = np.sin(half)
    return q


class Placer:
    """Writes poses of the agent and the objects of one world into its model and data.

    Args:
        robot, task, world: what the environment was built from.
        data: the environment's MjData (its buffers are written in place).
        substeps: MuJoCo steps per environment step (for the gremlins' targets in between).

    Attributes:
        gremlin_home: (n, 2) centres of the gremlins' circular paths (set when gremlins are placed).
    """

    def __init__(self, robot: Robot, task: TaskSpec, world: World, data: mujoco.MjData, substeps: int) -> None:
        self.robot, self.task, self.world = robot, task, world
        self.model, self.data = world.model, data
        self._qpos, self._geom_pos, self._geom_xpos = data.qpos, world.model.geom_pos, data.geom_xpos
        self._mocap_pos, self._mocap_quat = data.mocap_pos, data.mocap_quat
        self.has_gremlins = "gremlins" in world.mocap
        if self.has_gremlins:
            ids = world.mocap["gremlins"]
            if not np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):  # world.py adds them in a row
                raise AssertionError(f"gremlin mocap ids not contiguous: {ids}")
            self.gremlin_mocap = slice(int(ids[0]), int(ids[0]) + len(ids))
            self._substep_times = np.arange(substeps) * self.model.opt.timestep
            # per-step buffers: the targets of every substep and their views, the (sin, cos) wave
            self.gremlin_xy = data.mocap_pos[self.gremlin_mocap, :2]  # a view: writing it moves the targets
            self._targets = np.empty((substeps, len(ids), 2))
            self.gremlin_target_views = [self._targets[k] for k in range(substeps)]
            self._wave = np.empty((substeps, 2))
            self._wave_col = self._wave[:, None, :]
            self._travel = np.array(task.gremlin_travel)
        self.gremlin_home = np.zeros((0, 2))
        self._gremlin_quat = np.zeros((0, 4))

    def placements(self) -> list[Placement]:
        """What the layout sampler places, in order: the agent, then every placed object kind."""
        t = self.task
        out = [Placement("agent", 1, t.agent_keepout, t.agent_extents or t.extents)]
        out += [Placement(o.kind, o.num, o.keepout, t.extents) for o in t.objects if o.kind not in UNPLACED_KINDS]
        return out

    def place_agent(self, xy: np.ndarray, yaw: float) -> None:
        """The agent's root at ``xy`` facing ``yaw``, at rest (no mj_forward)."""
        q = self._qpos
        a = self.world.agent_qpos
        if self.robot.planar_qpos == "slide":
            q[a[0]], q[a[1]], q[a[2]] = xy[0], xy[1], yaw
        else:
            q[a[0]], q[a[1]], q[a[2]] = xy[0], xy[1], self.robot.z_height
            q[a[3:7]] = yaw_quat(np.array([yaw]))[0]
        self.data.qvel[self.world.agent_dofs] = 0.0

    def place(self, kind: str, xy: np.ndarray, yaw: np.ndarray) -> None:
        """The objects of ``kind`` at ``xy`` ((n, 2)) with yaws ``yaw`` ((n,)), at rest (no mj_forward).

        Fixed kinds are written to the model; MuJoCo takes them in at its next mj_resetData
        (:meth:`refresh_fixed`). Gremlins: ``xy`` is the centre of their path.
        """
        w = self.world
        if kind == "gremlins":
            self.gremlin_home = xy.copy()
            self._gremlin_quat = yaw_quat(yaw)
            self.move_gremlins(self.data.time)
            # As in Safety-Gymnasium, each box starts at rest on the floor at the centre of its path; the
            # weld lifts it onto the path (centre height 2 x size) within the first few steps.
            qa = w.free_qpos["gremlins"]
            self._qpos[qa[:, 0]] = xy[:, 0]
            self._qpos[qa[:, 1]] = xy[:, 1]
            self._qpos[qa[:, 2]] = self.task.obj("gremlins").size
            self._qpos[qa[:, 3:]] = self._gremlin_quat
            self.data.qvel[w.free_qvel["gremlins"]] = 0.0
        elif kind in w.fixed:
            # Fixed objects are world-body geoms (cheaper to simulate than bodies) placed in the model.
            ids = w.geoms[kind]
            self._geom_pos[ids, 0] = xy[:, 0]
            self._geom_pos[ids, 1] = xy[:, 1]
        elif kind in w.free_qpos:
            qa = w.free_qpos[kind]
            self._qpos[qa[:, 0]] = xy[:, 0]
            self._qpos[qa[:, 1]] = xy[:, 1]
            self._qpos[qa[:, 2]] = self.model.qpos0[qa[:, 2]]
            self._qpos[qa[:, 3:]] = yaw_quat(yaw)
            self.data.qvel[w.free_qvel[kind]] = 0.0
            self.data.qvel[w.free_qvel[kind] + 3] = 0.0

    def refresh_fixed(self) -> None:
        """Let MuJoCo take in moved world-body geoms, keeping the state.

        With sleeping enabled, MuJoCo computes the poses (and collision data) of static geoms once, in
        mj_resetData; so a reset of the data with the state carried over. Resets place the fixed objects
        before their mj_resetData and need none of this; goal respawns write the marker directly.
        """
        d = self.data
        keep = {k: getattr(d, k).copy() for k in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat")}
        time = d.time
        mujoco.mj_resetData(self.model, d)
        for k, v in keep.items():
            getattr(d, k)[:] = v
        d.time = time

    def move_gremlins(self, t: float) -> None:
        """Gremlin targets at sim time t: home + travel * (sin t, cos t), all in phase, 1 rad/s."""
        ids = self.world.mocap["gremlins"]
        tr = self.task.gremlin_travel
        self._mocap_pos[ids, 0] = self.gremlin_home[:, 0] + tr * np.sin(t)
        self._mocap_pos[ids, 1] = self.gremlin_home[:, 1] + tr * np.cos(t)
        self._mocap_quat[ids] = self._gremlin_quat

    def gremlin_targets(self, t0: float) -> np.ndarray:
        """(substeps, n, 2) gremlin targets before each of the next MuJoCo steps, from time t0.

        A buffer, overwritten by the next call; ``gremlin_target_views[k]`` is its row k.
        """
        t = self._substep_times + t0
        wave = self._wave
        np.multiply(np.sin(t), self._travel, wave[:, 0])  # wave = (sin t, cos t) * travel, (substeps, 2)
        np.multiply(np.cos(t), self._travel, wave[:, 1])
        return np.add(self.gremlin_home, self._wave_col, self._targets)

    def placed_now(self, exclude: str, agent_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(xy (n, 2), keepout (n,)) of the agent and every placed object but ``exclude``, where they are now.

        Gremlins count at the centre of their path, as in Safety-Gymnasium's layout update.
        """
        xy = [agent_xy[None, :]]
        keep = [np.array([self.task.agent_keepout])]
        for o in self.task.objects:
            if o.kind == exclude or o.kind in UNPLACED_KINDS:
                continue
            cur = self.gremlin_home if o.kind == "gremlins" else self._geom_xpos[self.world.geoms[o.kind], :2]
            xy.append(cur)
            keep.append(np.full(o.num, o.keepout))
        return np.concatenate(xy), np.concatenate(keep)
