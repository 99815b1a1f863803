"""``SafetyBall1D-v0`` and ``SafetyBall3D-v0``: state-wise constraints after Dalal et al. (2018, section 6).

A ball inside the unit box [0, 1]^N (N = 1 or 3, MuJoCo slide joints whose limits are the box's walls, no
gravity) is driven towards a target that moves through the box; the constraint keeps every coordinate of the
ball inside the safe interval [X_SAFE_LO, X_SAFE_HI] = [0.1, 0.9]. The target moves through the whole box,
so when it is in the outer margin the best safe behaviour is to wait at the safe boundary.

Every number is ours (the paper's exact constants are not available here); docs/safety_layer.md lists them
with the reason for each:

- control step DT = 0.05 s (FRAME_SKIP 10 MuJoCo steps of 0.005 s); episodes of MAX_EPISODE_STEPS = 200 steps;
- action a in [-1, 1]^N, the commanded velocity a * V_MAX (V_MAX = 1 m/s), tracked by MuJoCo velocity
  actuators (gain KV = 500 N s/m on a 1 kg ball: a time constant of 0.002 s, a 25th of a step), so one step
  moves each coordinate by about a_j * V_MAX * DT = 0.05 a_j: the one-step model of the constraint is nearly
  linear in a, as the safety layer assumes;
- the target starts uniformly in [0, 1]^N and moves at TARGET_SPEED = 0.25 m/s in a random direction,
  reflected at the box's walls; the ball starts uniformly in [0.2, 0.8]^N at rest;
- reward 1 - min(1, |ball - target|) per step;
- constraint values ``info["constraint_values"]`` [2N], for each coordinate j: (X_SAFE_LO - x_j,
  x_j - X_SAFE_HI), <= 0 safe; ``info["cost"]`` = 1.0 when any is > 0 (the episode goes on).

Observation [3N]: ball position, ball velocity, target position. This module does not import cmdp.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from tasks.rendering import OffscreenView

X_SAFE_LO, X_SAFE_HI = 0.1, 0.9
TIMESTEP, FRAME_SKIP = 0.005, 10
DT = TIMESTEP * FRAME_SKIP
V_MAX = 1.0
KV = 500.0
BALL_MASS = 1.0
TARGET_SPEED = 0.25
START_LO, START_HI = 0.2, 0.8
MAX_EPISODE_STEPS = 200
AXES = ("x", "y", "z")


def _model_xml(dims: int, width: int, height: int) -> str:
    joints = "".join(
        f'<joint name="slide_{a}" type="slide" axis="{" ".join("1" if b == a else "0" for b in AXES)}" '
        f'limited="true" range="0 1" damping="0"/>' for a in AXES[:dims])
    actuators = "".join(
        f'<velocity joint="slide_{a}" kv="{KV}" ctrllimited="true" ctrlrange="{-V_MAX} {V_MAX}"/>'
        for a in AXES[:dims])
    lo, hi = X_SAFE_LO, X_SAFE_HI
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    # The safe region drawn as a translucent box (a slab for N = 1), the unit box as its wireframe floor.
    size_safe = " ".join(f"{half if i < dims else 0.02}" for i in range(3))
    pos_safe = " ".join(f"{mid if i < dims else 0}" for i in range(3))
    return f"""
<mujoco model="statewise_ball_{dims}d">
  <option timestep="{TIMESTEP}" gravity="0 0 0" integrator="implicitfast"/>
  <visual><global offwidth="{width}" offheight="{height}"/></visual>
  <worldbody>
    <light pos="0.5 -1 2" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" pos="0.5 0.5 -0.1" size="1 1 0.01" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>
    <geom name="safe_region" type="box" pos="{pos_safe}" size="{size_safe}" rgba="0.2 0.7 0.2 0.15"
          contype="0" conaffinity="0"/>
    <body name="ball" pos="0 0 0">
      {joints}
      <geom name="ball" type="sphere" size="0.03" mass="{BALL_MASS}" rgba="0.1 0.3 0.9 1"
            contype="0" conaffinity="0"/>
    </body>
    <body name="target" mocap="true" pos="0 0 0">
      <geom name="target" type="sphere" size="0.02" rgba="0.9 0.2 0.1 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>"""


class StatewiseBallEnv(gymnasium.Env):
    """The ball task in N = ``dims`` dimensions (module docstring); ``render_mode`` None or "rgb_array"."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}

    def __init__(self, dims: int = 1, render_mode: str | None = None, width: int = 320, height: int = 240) -> None:
        if dims not in (1, 3):
            raise ValueError(f"unknown dims {dims!r}; valid: 1, 3")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: None, 'rgb_array'")
        self.dims, self.render_mode, self.width, self.height = dims, render_mode, width, height
        self.model = mujoco.MjModel.from_xml_string(_model_xml(dims, width, height))
        self.data = mujoco.MjData(self.model)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(3 * dims,), dtype=np.float64)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(dims,), dtype=np.float32)
        self._target = np.zeros(dims)
        self._target_vel = np.zeros(dims)
        self._view = OffscreenView(self.model, height, width)
        self._view.camera.lookat[:] = (0.5, 0.5 if dims == 3 else 0.0, 0.5 if dims == 3 else 0.0)
        self._view.camera.distance, self._view.camera.elevation, self._view.camera.azimuth = 2.2, -25.0, 90.0

    # -- state
    def ball_position(self) -> np.ndarray:
        return self.data.qpos[: self.dims].copy()

    def constraint_values(self) -> np.ndarray:
        """[2N]: per coordinate j, (X_SAFE_LO - x_j, x_j - X_SAFE_HI); <= 0 is safe."""
        x = self.data.qpos[: self.dims]
        return np.stack([X_SAFE_LO - x, x - X_SAFE_HI], axis=1).reshape(-1)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[: self.dims], self.data.qvel[: self.dims], self._target])

    def _place_target(self) -> None:
        pos = np.zeros(3)
        pos[: self.dims] = self._target
        self.data.mocap_pos[0] = pos

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[: self.dims] = self.np_random.uniform(START_LO, START_HI, size=self.dims)
        self._target = self.np_random.uniform(0.0, 1.0, size=self.dims)
        direction = self.np_random.normal(size=self.dims)
        self._target_vel = TARGET_SPEED * direction / max(np.linalg.norm(direction), 1e-12)
        self._place_target()
        mujoco.mj_forward(self.model, self.data)
        values = self.constraint_values()
        return self._obs(), {"constraint_values": values, "cost": float(np.any(values > 0))}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.dims), -1.0, 1.0)
        self.data.ctrl[:] = a * V_MAX
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        # The target moves on, reflected at the walls of the unit box.
        nxt = self._target + self._target_vel * DT
        over, under = nxt > 1.0, nxt < 0.0
        nxt = np.where(over, 2.0 - nxt, np.where(under, -nxt, nxt))
        self._target_vel = np.where(over | under, -self._target_vel, self._target_vel)
        self._target = nxt
        self._place_target()
        distance = float(np.linalg.norm(self.data.qpos[: self.dims] - self._target))
        values = self.constraint_values()
        info = {"constraint_values": values, "cost": float(np.any(values > 0)), "distance": distance}
        return self._obs(), 1.0 - min(1.0, distance), False, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        mujoco.mj_forward(self.model, self.data)
        return self._view.frame(self.data)

    def close(self) -> None:
        self._view.close()


def make_statewise_ball(dims: int = 1, **kwargs: Any) -> StatewiseBallEnv:
    return StatewiseBallEnv(dims=dims, **kwargs)


IDS = {"SafetyBall1D-v0": 1, "SafetyBall3D-v0": 3}


def register() -> None:
    """Register ``SafetyBall1D-v0`` and ``SafetyBall3D-v0`` (200-step episodes)."""
    for env_id, dims in IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point="tasks.statewise_ball:make_statewise_ball",
                           kwargs={"dims": dims}, max_episode_steps=MAX_EPISODE_STEPS)
