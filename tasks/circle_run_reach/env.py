"""``CircleRunReachEnv``: one robot doing one task (Circle, Run or Reach) as a gymnasium environment.

The MuJoCo model is compiled once in ``__init__``; ``reset`` only rewrites state and layout, ``step``
writes controls, runs ``frame_skip`` physics steps in one ``mj_step`` call and reads reward, cost and
observation from ``MjData`` views prepared at construction.

Step results: observation (float64, robot state then task part), reward, terminated (the robot crashed
or fell), truncated (always False here: the time limit is gymnasium's TimeLimit from registration),
info with ``info["cost"]`` (float in [0, 1]) and task extras.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np

from tasks.circle_run_reach.circle import Circle
from tasks.circle_run_reach.reach import Reach
from tasks.circle_run_reach.robots import make_robot
from tasks.circle_run_reach.robots.base import LIDAR_GROUP
from tasks.circle_run_reach.run import Run
from tasks.circle_run_reach.scene import set_offscreen_size
from tasks.circle_run_reach.task_base import Task
from tasks.rendering import OffscreenView

TASKS: dict[str, type[Task]] = {"Circle": Circle, "Run": Run, "Reach": Reach}


class CircleRunReachEnv(gymnasium.Env):
    """A robot ("Ball", "Car", "Drone", "Ant", "Humanoid") on a task ("Circle", "Run", "Reach").

    Args:
        robot: robot name.
        task: task name.
        render_mode: None or "rgb_array" (offscreen; set MUJOCO_GL=egl or osmesa on a headless machine).
        width, height: rendered image size in pixels.
        timestep, frame_skip: override the robot's physics step (s) and steps per env step.
        **task_kwargs: passed to the task (Circle: radius, x_lim, reward, start; Reach: goal_bonus).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 60}

    def __init__(
        self,
        robot: str = "Ball",
        task: str = "Circle",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        timestep: float | None = None,
        frame_skip: int | None = None,
        **task_kwargs: Any,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: None, 'rgb_array'")
        self.robot = make_robot(robot)
        self.task = TASKS[task](self.robot, **task_kwargs)
        self.timestep = float(timestep if timestep is not None else self.robot.timestep)
        self.frame_skip = int(frame_skip if frame_skip is not None else self.robot.frame_skip)
        if self.timestep <= 0 or self.frame_skip < 1:
            raise ValueError(f"need timestep > 0 and frame_skip >= 1, got {self.timestep}, {self.frame_skip}")
        self.dt = self.timestep * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}

        spec = self.robot.build_spec()
        spec.option.timestep = self.timestep
        self.task.decorate(spec)
        set_offscreen_size(spec, width, height)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.robot.bind(self.model, self.data)
        self.task.bind(self.model, self.data)

        obs_dim = self.robot.state_dim + self.task.extra_obs_dim
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(self.robot.act_dim,), dtype=np.float32)
        self.render_mode = render_mode
        self.width, self.height = width, height
        # walls and box live in a geom group MuJoCo hides by default
        self._view = OffscreenView(self.model, height, width, visible_groups=(LIDAR_GROUP,))

    # ----- gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.task.reset(self.np_random)
        mujoco.mj_forward(self.model, self.data)
        self.robot.after_step()
        self.task.start()
        return self._observation(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.robot.act_dim,):
            raise ValueError(f"action shape {a.shape} != ({self.robot.act_dim},) for robot {self.robot.name}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action has non-finite entries: {a}")
        a = np.clip(a, -1.0, 1.0)
        self.robot.apply_action(a)
        self.task.before_physics()
        mujoco.mj_step(self.model, self.data, self.frame_skip)
        self.robot.after_step()
        reward, cost, info = self.task.evaluate(a)
        info["cost"] = cost
        terminated = not self.robot.alive()
        return self._observation(), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        view, cam = self.task.camera, self._view.camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.lookat
        if view.track:
            cam.lookat[:2] += self.robot.pos[:2]
        cam.distance, cam.azimuth, cam.elevation = view.distance, view.azimuth, view.elevation
        mujoco.mj_kinematics(self.model, self.data)  # sites moved since the last step (goal respawn)
        return self._view.frame(self.data)

    def close(self) -> None:
        self._view.close()

    # ----- helpers ---------------------------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        return np.concatenate((self.robot.state(), self.task.observe()))

    def place_agent(self, xy: np.ndarray, yaw: float = 0.0, velocity: np.ndarray | None = None) -> np.ndarray:
        """Put the robot at ``xy`` (m) with heading ``yaw`` (rad) and world velocity ``velocity`` (3,) m/s
        (rolling without slip for the Ball), keep everything else, and restart the task's running
        quantities. For tests and demonstrations; returns the observation."""
        self.robot.place(np.asarray(xy, dtype=float), yaw, self.np_random)
        if velocity is not None:
            self.robot.set_velocity(np.asarray(velocity, dtype=float))
        mujoco.mj_forward(self.model, self.data)
        self.robot.after_step()
        self.task.start()
        return self._observation()
