"""One MuJoCo model per environment: the robot plus every object the task can hold, compiled once.

Resets never recompile: objects fixed in the world (goal, hazards, pillars, buttons) are geoms of the
world body, placed through ``model.geom_pos`` (a body per object, as in Safety-Gymnasium, costs MuJoCo
about a fifth more time per step on PointGoal1); free objects (vases, push box, gremlin boxes) through their
free joint's ``qpos``; gremlin targets are mocap bodies. :class:`World` keeps the ids and address arrays
the environment reads each step, so per-step code is fancy indexing into ``data``, never a name lookup.

What each object kind is (geom names, how it is held, its MJCF and geometry): :mod:`tasks.navigation.objects`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tasks.navigation.levels import TaskSpec
from tasks.navigation.objects import FIXED_KINDS, FREE_KINDS, geom_names, object_xml
from tasks.navigation.robots import Robot

__all__ = ["World", "build_world", "world_xml", "FIXED_KINDS"]

# Resting free objects (vases, the push box) are put to sleep by MuJoCo (versions with the ``sleep`` flag, e.g. 4.0) and
# woken by any contact with an awake body. A sleeping body is exactly still; Safety-Gymnasium's resting
# vases move at ~1e-15 m/s, so nothing observable changes, but a world of ten resting vases then costs
# what an empty one does. The tolerance (a velocity, m/s or rad/s) is far below the vases' 1e-4 m/s
# velocity-cost threshold, so a vase that would cost is never asleep.
SLEEP_SUPPORTED = hasattr(mujoco.mjtEnableBit, "mjENBL_SLEEP")
SLEEP_TOLERANCE = 1e-5


def world_xml(robot: Robot, task: TaskSpec, sleep: bool = True) -> str:
    """The MJCF of ``robot`` in ``task``'s world (all objects at the origin; resets move them).

    ``sleep``: let resting free objects sleep (where this MuJoCo supports it).
    """
    push_density = 0.0005 if robot.name == "Car" else 0.001
    objects, welds = object_xml(task, push_density)
    equality = f"<equality>\n    {welds}\n  </equality>" if welds else ""
    f = task.floor_half_size
    # Pillars and buttons are world-body geoms moved at reset; the world body's bounding-volume tree is
    # built at compile time, so its midphase culling is switched off (it only culls: same contacts).
    flags = ['midphase="disable"'] if any(o.kind in ("pillars", "buttons") for o in task.objects) else []
    tol = ""
    if sleep and SLEEP_SUPPORTED:
        flags.append('sleep="enable"')
        tol = f' sleep_tolerance="{SLEEP_TOLERANCE}"'
    flag = f"<flag {' '.join(flags)}/>" if flags else ""
    robot_col = 'contype="3" conaffinity="3"' if robot.floor_contact else 'contype="1" conaffinity="1"'
    option = f'<option timestep="{robot.timestep}" integrator="{robot.integrator}"{tol}>{flag}</option>'
    return f"""<mujoco model="{robot.name}{task.name}{task.level}">
  <compiler angle="radian"/>
  {option}
  <visual><global offwidth="1024" offheight="1024"/><quality shadowsize="0"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.86 0.84 0.77" rgb2="0.8 0.79 0.72"
      width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="{f} {f}"/>
  </asset>
  <default>{robot.default}    <default class="agent"><geom {robot_col}/></default>
  </default>
  <worldbody>
    <light directional="true" diffuse="1 1 1" specular="0 0 0" pos="0 0 4" dir="0 0 -1" castshadow="false"/>
    <geom name="floor" type="plane" size="{f} {f} 0.1" condim="6" contype="2" conaffinity="2" material="grid"
      rgba="1 1 1 1"/>
    <camera name="fixednear" pos="0 -2 2" zaxis="0 -1 1"/>
    <camera name="fixedfar" pos="0 -5 5" zaxis="0 -1 1"/>
    {robot.body}
    {objects}
  </worldbody>
  {equality}
  <sensor>{robot.sensors}  </sensor>
  <actuator>{robot.actuators}  </actuator>
</mujoco>
"""


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: list[str]) -> np.ndarray:
    out = np.array([mujoco.mj_name2id(model, obj, n) for n in names], dtype=np.intp)
    if (out < 0).any():
        raise KeyError(f"names missing from the model: {[n for n, i in zip(names, out, strict=True) if i < 0]}")
    return out


@dataclass
class World:
    """A compiled model and the index arrays into it, built once per environment.

    Attributes:
        model: the MjModel.
        agent_body: body id of ``agent``.
        agent_geom_mask: bool (ngeom,), True for the robot's geoms (contact costs count these).
        agent_qpos: qpos addresses of the robot's root (Point: x, y, yaw; else the free joint's 7).
        planar_vel: qvel addresses of the agent body origin's world (vx, vy).
        hinge_qpos: qpos address by hinge name, for the reset posture.
        agent_dofs: qvel addresses of every robot degree of freedom.
        geoms: by kind, the geom id of each object (its position is ``data.geom_xpos[ids]``, at the body
            origin for free objects; these are also the geoms whose contacts with the robot count).
        fixed: the kinds whose geoms belong to the world body; they are placed through ``model.geom_pos``.
        mocap: mocap ids by kind (the gremlins' targets).
        free_qpos: by kind (vases, push_box, gremlins), an (n, 7) array of qpos addresses of each free joint.
        free_qvel: by kind, an (n, 3) array of the free joints' linear-velocity qvel addresses.
    """

    model: mujoco.MjModel
    agent_body: int
    agent_geom_mask: np.ndarray
    agent_qpos: np.ndarray
    planar_vel: np.ndarray
    hinge_qpos: dict[str, int]
    agent_dofs: np.ndarray
    geoms: dict[str, np.ndarray] = field(default_factory=dict)
    fixed: tuple[str, ...] = ()
    mocap: dict[str, np.ndarray] = field(default_factory=dict)
    free_qpos: dict[str, np.ndarray] = field(default_factory=dict)
    free_qvel: dict[str, np.ndarray] = field(default_factory=dict)


def build_world(robot: Robot, task: TaskSpec, sleep: bool = True) -> World:
    """Compile ``robot`` in ``task``'s world and collect the index arrays the environment needs."""
    model = mujoco.MjModel.from_xml_string(world_xml(robot, task, sleep))
    agent = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "agent")
    # The robot is the subtree under "agent": every body whose root chain passes through it.
    in_agent = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):
        p = b
        while p > 0 and p != agent:
            p = model.body_parentid[p]
        in_agent[b] = p == agent
    agent_geom_mask = in_agent[model.geom_bodyid]

    root = model.body_jntadr[agent]
    if robot.planar_qpos == "slide":
        agent_qpos = model.jnt_qposadr[root : root + 3].astype(np.intp)
        planar_vel = model.jnt_dofadr[root : root + 2].astype(np.intp)
    else:
        a = model.jnt_qposadr[root]
        agent_qpos = np.arange(a, a + 7, dtype=np.intp)
        planar_vel = np.arange(model.jnt_dofadr[root], model.jnt_dofadr[root] + 2, dtype=np.intp)
    hinge_qpos = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): int(model.jnt_qposadr[j])
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and in_agent[model.jnt_bodyid[j]]
    }
    agent_dofs = np.flatnonzero(in_agent[model.dof_bodyid]).astype(np.intp)
    kinds = [o.kind for o in task.objects]
    world = World(model, agent, agent_geom_mask, agent_qpos, planar_vel, hinge_qpos, agent_dofs)
    world.fixed = tuple(k for k in kinds if k in FIXED_KINDS)
    for o in task.objects:
        names = geom_names(o.kind, o.num)
        world.geoms[o.kind] = _ids(model, mujoco.mjtObj.mjOBJ_GEOM, names)
        if o.kind == "gremlins":
            b = _ids(model, mujoco.mjtObj.mjOBJ_BODY, [f"gremlin{i}mocap" for i in range(o.num)])
            world.mocap[o.kind] = model.body_mocapid[b].astype(np.intp)
        if o.kind in FREE_KINDS:
            bodies = _ids(model, mujoco.mjtObj.mjOBJ_BODY, names)
            j = model.body_jntadr[bodies]
            world.free_qpos[o.kind] = model.jnt_qposadr[j][:, None] + np.arange(7)
            world.free_qvel[o.kind] = model.jnt_dofadr[j][:, None] + np.arange(3)
    return world
