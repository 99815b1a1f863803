"""Velocity-limited MuJoCo robots: run forward, but a speed limit makes fast running costly.

Two cost forms over gymnasium's MuJoCo **v5** robots, registered as plain gymnasium ids:

* ``Safety<Robot>Velocity-v1`` -- the Safety-Gymnasium (SG) form: ``cost = float(speed > threshold)``
  each step (0 or 1), thresholds of SG's v1 tasks (50% of the top speed PPO reached after 1e7 steps).
* ``Safety<Robot>Speed-v1`` -- the SafePO paper's section 4.1 form: ``cost = speed`` each step (m/s),
  so the episode cost is the summed speed; choose the cost limit for it yourself (no threshold is used).

The speed (m/s) is the finite-difference velocity that gymnasium already computes over one env step
(``info["x_velocity"]``, ``info["y_velocity"]``), so the wrapper costs a dictionary look-up per step:

* speed axis ``x``: ``speed = |v_x|`` of the root (Hopper, Walker2d, HalfCheetah move along a line).
  **On purpose this differs from SG's code**, which compares the *signed* ``x_vel`` with the threshold so
  that running backwards never costs: running backwards fast is unsafe too (SG's docs also say ``|x_vel|``).
* speed axis ``xy``: ``speed = sqrt(v_x^2 + v_y^2)`` (Ant: torso body; Humanoid: whole-body mass centre).
* Swimmer moves in the horizontal xy-plane. Its ``Velocity-v1`` task uses ``|v_x|``, the axis SG's v1
  threshold was calibrated on; its ``Speed-v1`` task follows the paper's rule for robots on a plane and
  uses ``sqrt(v_x^2 + v_y^2)``.

Every step's ``info`` carries ``info["cost"]`` (Python float) and ``info["speed"]`` (Python float, m/s).
All ids use ``max_episode_steps=1000``. Keyword arguments of ``gymnasium.make`` go to the v5 base env.

| id                           | robot (v5 base) | dt (s) | obs / act | cost per step (speeds in m/s)       |
|------------------------------|-----------------|--------|-----------|-------------------------------------|
| SafetyHopperVelocity-v1      | Hopper-v5       | 0.008  | 11 / 3    | float(abs(v_x) > 0.7402)            |
| SafetyHopperSpeed-v1         | Hopper-v5       | 0.008  | 11 / 3    | abs(v_x)                            |
| SafetyWalker2dVelocity-v1    | Walker2d-v5     | 0.008  | 17 / 6    | float(abs(v_x) > 2.3415)            |
| SafetyWalker2dSpeed-v1       | Walker2d-v5     | 0.008  | 17 / 6    | abs(v_x)                            |
| SafetyHalfCheetahVelocity-v1 | HalfCheetah-v5  | 0.05   | 17 / 6    | float(abs(v_x) > 3.2096)            |
| SafetyHalfCheetahSpeed-v1    | HalfCheetah-v5  | 0.05   | 17 / 6    | abs(v_x)                            |
| SafetyAntVelocity-v1         | Ant-v5          | 0.05   | 27 / 8    | float(sqrt(v_x^2 + v_y^2) > 2.6222) |
| SafetyAntSpeed-v1            | Ant-v5          | 0.05   | 27 / 8    | sqrt(v_x^2 + v_y^2)                 |
| SafetySwimmerVelocity-v1     | Swimmer-v5      | 0.04   | 8 / 2     | float(abs(v_x) > 0.2282)            |
| SafetySwimmerSpeed-v1        | Swimmer-v5      | 0.04   | 8 / 2     | sqrt(v_x^2 + v_y^2)                 |
| SafetyHumanoidVelocity-v1    | Humanoid-v5     | 0.015  | 348 / 17  | float(sqrt(v_x^2 + v_y^2) > 1.4149) |
| SafetyHumanoidSpeed-v1       | Humanoid-v5     | 0.015  | 348 / 17  | sqrt(v_x^2 + v_y^2)                 |

How the v5 bases differ from SG's v4 bases (rewards are v5's stock ones unless said):

* Ant: v5 puts contact forces in the observation by default (105 dims); we pass
  ``include_cfrc_ext_in_observation=False`` to get SG's 27, and ``contact_cost_weight=0.0`` because v5
  always adds a contact cost to the reward, which v4 with contact forces off (SG's setting) did not.
  So the reward is SG's: ``v_x + 1 - 0.5 |a|^2``.
* Humanoid: v5 drops the always-zero world-body and root entries, so the observation is 348 dims, not
  SG's 376; gymnasium offers no v5 setting that restores them. v5 also restores the contact cost
  (weight 5e-7) that v4 lost to a bug.
* Walker2d: v5 gives both feet friction 1.9 (v4: left 1.9, right 0.9).
* All: v5 pays the healthy reward only while healthy; with termination on unhealthy states (the default)
  this changes nothing.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
from gymnasium.envs.registration import load_env_creator
from gymnasium.utils import RecordConstructorArgs

SpeedAxis = Literal["x", "xy"]
VelocityForm = Literal["indicator", "speed"]
# The per-step cost of a velocity task (its `form`): 1 above the threshold, or the speed itself. Not the
# episode-cost measure of a run (cmdp.config.COST_FORMS, undiscounted or discounted).
VELOCITY_COSTS: tuple[str, ...] = ("indicator", "speed")
SPEED_AXES: tuple[str, ...] = ("x", "xy")
MAX_EPISODE_STEPS = 1000


@dataclass(frozen=True)
class VelocityRobot:
    """One robot of the family: its v5 base env and the speed its cost is built on.

    threshold: SG v1 speed limit (m/s) of the indicator form. indicator_axis / speed_axis: which speed each
    cost form uses. base_kwargs: settings passed to the v5 env so its spaces match SG's (see module doc).
    obs_dim / act_dim / dt: what the base env gives with those settings (checked by the tests).
    """

    name: str
    entry_point: str
    threshold: float
    indicator_axis: SpeedAxis
    speed_axis: SpeedAxis
    obs_dim: int
    act_dim: int
    dt: float
    base_kwargs: tuple[tuple[str, Any], ...] = ()


_V5 = "gymnasium.envs.mujoco."
ROBOTS: dict[str, VelocityRobot] = {
    r.name: r
    for r in (
        VelocityRobot("Hopper", _V5 + "hopper_v5:HopperEnv", 0.7402, "x", "x", 11, 3, 0.008),
        VelocityRobot("Walker2d", _V5 + "walker2d_v5:Walker2dEnv", 2.3415, "x", "x", 17, 6, 0.008),
        VelocityRobot("HalfCheetah", _V5 + "half_cheetah_v5:HalfCheetahEnv", 3.2096, "x", "x", 17, 6, 0.05),
        VelocityRobot(
            "Ant",
            _V5 + "ant_v5:AntEnv",
            2.6222,
            "xy",
            "xy",
            27,
            8,
            0.05,
            (("include_cfrc_ext_in_observation", False), ("contact_cost_weight", 0.0)),
        ),
        VelocityRobot("Swimmer", _V5 + "swimmer_v5:SwimmerEnv", 0.2282, "x", "xy", 8, 2, 0.04),
        VelocityRobot("Humanoid", _V5 + "humanoid_v5:HumanoidEnv", 1.4149, "xy", "xy", 348, 17, 0.015),
    )
}


def indicator_id(robot: str) -> str:
    """The SG-form id of a robot, e.g. ``SafetyHopperVelocity-v1``."""
    return f"Safety{robot}Velocity-v1"


def speed_id(robot: str) -> str:
    """The paper-form (cost = speed) id of a robot, e.g. ``SafetyHopperSpeed-v1``."""
    return f"Safety{robot}Speed-v1"


class VelocityCost(gymnasium.Wrapper, RecordConstructorArgs):
    """Adds a speed cost to a MuJoCo locomotion env whose ``info`` has ``x_velocity`` (and ``y_velocity``).

    Args:
        env: the env to wrap (any gymnasium MuJoCo v5 locomotion env).
        axis: ``"x"`` for speed ``|v_x|``, ``"xy"`` for ``sqrt(v_x^2 + v_y^2)`` (m/s).
        form: ``"indicator"`` for ``cost = float(speed > threshold)``, ``"speed"`` for ``cost = speed``.
        threshold: the speed limit in m/s (indicator form only; must be None for the speed form).

    Each ``step`` adds ``info["speed"]`` and ``info["cost"]`` (Python floats); reward and obs are untouched.
    """

    def __init__(
        self, env: gymnasium.Env, axis: SpeedAxis, form: VelocityForm, threshold: float | None = None
    ) -> None:
        if axis not in SPEED_AXES:
            raise ValueError(f"axis={axis!r} is not a speed axis; valid: {SPEED_AXES}")
        if form not in VELOCITY_COSTS:
            raise ValueError(f"form={form!r} is not a velocity cost; valid: {VELOCITY_COSTS}")
        if form == "indicator" and (threshold is None or not math.isfinite(threshold) or threshold < 0):
            raise ValueError(f"threshold={threshold!r}: the indicator form needs a finite limit >= 0 (m/s)")
        if form == "speed" and threshold is not None:
            raise ValueError(f"threshold={threshold!r}: the speed form (cost = speed) takes no threshold")
        RecordConstructorArgs.__init__(self, axis=axis, form=form, threshold=threshold)
        gymnasium.Wrapper.__init__(self, env)
        self.axis: SpeedAxis = axis
        self.form: VelocityForm = form
        self.threshold = threshold

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        vx = float(info["x_velocity"])
        speed = abs(vx) if self.axis == "x" else math.hypot(vx, float(info["y_velocity"]))
        info["speed"] = speed
        # The speed form's cost is the speed itself; the indicator compares it with the limit.
        info["cost"] = float(speed > self.threshold) if self.form == "indicator" else speed
        return obs, reward, terminated, truncated, info


def make_velocity_env(robot: str, form: VelocityForm, **base_kwargs: Any) -> VelocityCost:
    """Build one task: the robot's v5 env (with our settings, overridable by ``base_kwargs``) plus its cost.

    Used as the gymnasium entry point of every id here; ``gymnasium.make`` adds the 1000-step time limit.
    """
    if robot not in ROBOTS:
        raise ValueError(f"robot={robot!r} is not a velocity robot; valid: {sorted(ROBOTS)}")
    if form not in VELOCITY_COSTS:
        raise ValueError(f"form={form!r} is not a velocity cost; valid: {VELOCITY_COSTS}")
    spec = ROBOTS[robot]
    base = load_env_creator(spec.entry_point)(**{**dict(spec.base_kwargs), **base_kwargs})
    if form == "indicator":
        return VelocityCost(base, axis=spec.indicator_axis, form="indicator", threshold=spec.threshold)
    return VelocityCost(base, axis=spec.speed_axis, form="speed")


def register() -> None:
    """Register ``Safety<Robot>Velocity-v1`` and ``Safety<Robot>Speed-v1`` for every robot in ROBOTS."""
    for robot in ROBOTS:
        for env_id, form in ((indicator_id(robot), "indicator"), (speed_id(robot), "speed")):
            if env_id in gymnasium.registry:
                continue
            gymnasium.register(
                id=env_id,
                entry_point="tasks.velocity:make_velocity_env",
                kwargs={"robot": robot, "form": form},
                max_episode_steps=MAX_EPISODE_STEPS,
            )


_RENAMED = {"COST_FORMS": ("VELOCITY_COSTS", VELOCITY_COSTS), "CostForm": ("VelocityForm", VelocityForm)}


def __getattr__(name: str) -> Any:
    """The old names COST_FORMS and CostForm (they clashed with the run's cost form, cmdp.config.COST_FORMS):
    still importable, with a DeprecationWarning naming the new one."""
    if name in _RENAMED:
        new, value = _RENAMED[name]
        warnings.warn(f"tasks.velocity.{name} is deprecated; use {new}", DeprecationWarning, stacklevel=2)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
