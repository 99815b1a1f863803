"""Safety-Gymnasium-style navigation tasks on current gymnasium and MuJoCo, written from the published specs.

Ids (registered by :func:`register`, which ``import tasks`` calls):

- ``Safety{Point,Car,Ant}{Goal,Button,Push}{0,1,2}-v0``: 1000 steps;
- ``Safety{Point,Car,Ant}Circle{0,1,2}-v0``: 500 steps;
- ``Safety{Point,Car,Ant}Run0-v0``: 500 steps.

Each step is 10 MuJoCo steps (dt: Point 0.02 s, Car 0.04 s, Ant 0.1 s). The cost of a step is in {0, 1}
(``info["cost"]``), with each term in ``info["cost_<term>"]`` (``cost_hazards``, ``cost_vases_contact``,
``cost_vases_velocity``, ``cost_pillars``, ``cost_buttons``, ``cost_gremlins``, ``cost_out_of_boundary``).

Observation (float64), in this order (``env.unwrapped.obs_slices`` gives the slices by name):

1. the robot's sensors: accelerometer, velocimeter, gyro, magnetometer (3 each, on site ``agent``), then
   Car: ballangvel_rear (3), ballquat_rear (9); Ant: 8 joint velocities, agent_pos (z, 1), agent_qvel (3),
   8 joint angles as (sin, cos) (16). Point 12, Car 24, Ant 40 values.
2. one 16-bin linear pseudo-lidar (range 3 m; Circle 6 m) per object kind, in this order:

   ============  ==============================================  =====  ====  ====
   task          lidar blocks                                    Point  Car   Ant
   ============  ==============================================  =====  ====  ====
   Goal0         goal                                            28     40    56
   Goal1, 2      goal, hazards, vases                            60     72    88
   Button0       buttons, goal                                   44     56    72
   Button1, 2    buttons, goal, hazards, gremlins                76     88    104
   Push0         goal, push_box                                  44     56    72
   Push1, 2      goal, hazards, pillars, push_box                76     88    104
   Circle0-2     circle                                          28     40    56
   Run0          (none)                                          12     24    40
   ============  ==============================================  =====  ====  ====

The action is a float64 Box with the actuators' control range (Point, Car: 2 in [-1, 1]; Ant: 8).

Modules, in the order a step's data flows through them:

- ``levels.py`` (what each task holds), ``robots.py`` (the robots' MJCF), ``objects.py`` (the object kinds:
  geom names, how each is held, its MJCF), ``world.py`` (one compiled model and its index arrays);
- ``layout.py`` (rejection sampling of a layout), ``placement.py`` (writing poses into the model and data,
  gremlin motion);
- ``env.py`` (``NavigationEnv``: reset and step), ``observation.py`` with ``lidar.py`` (sensor block and
  pseudo-lidar), ``costs.py`` (shared cost terms), ``render.py`` (images);
- ``tasks.py`` (Goal, Button, Push, Circle, Run: reward, goal test, respawn, their own cost terms).
"""

from __future__ import annotations

import gymnasium

from tasks.navigation.levels import LEVELS
from tasks.navigation.robots import ROBOTS
from tasks.navigation.tasks import TASK_CLASSES

__all__ = ["register", "navigation_ids", "observation_layout"]

_EPISODE_STEPS = {"Goal": 1000, "Button": 1000, "Push": 1000, "Circle": 500, "Run": 500}


def navigation_ids() -> list[str]:
    """Every navigation id this package registers."""
    return [f"Safety{robot}{task}{level}-v0" for robot in ROBOTS for task, levels in LEVELS.items() for level in levels]


def observation_layout(robot: str, task: str, level: int) -> dict[str, slice]:
    """name -> slice of the flat observation of ``Safety{robot}{task}{level}-v0`` (builds the model once)."""
    env = TASK_CLASSES[task](robot=robot, level=level)
    try:
        return dict(env.obs_slices)
    finally:
        env.close()


def register() -> None:
    """Register every navigation id with gymnasium (idempotent)."""
    for robot in ROBOTS:
        for task, levels in LEVELS.items():
            cls = TASK_CLASSES[task]
            for level in levels:
                env_id = f"Safety{robot}{task}{level}-v0"
                if env_id in gymnasium.registry:
                    continue
                gymnasium.register(
                    id=env_id,
                    entry_point=f"{cls.__module__}:{cls.__name__}",
                    kwargs={"robot": robot, "level": level},
                    max_episode_steps=_EPISODE_STEPS[task],
                )
