"""Rendering of a navigation world: an offscreen MuJoCo renderer and its camera, built on first use."""

from __future__ import annotations

import mujoco
import numpy as np

from tasks.rendering import offscreen_renderer

__all__ = ["CAMERAS", "WorldRenderer"]

CAMERAS = ("track", "fixednear", "fixedfar")


class WorldRenderer:
    """RGB images of one world.

    Args:
        model: the world's MjModel.
        agent_body: body id the "track" camera follows.
        height, width: image size in pixels.
        camera: "track" (follows the agent from 3.5 m, 50 degrees above), "fixednear" or "fixedfar".
    """

    def __init__(self, model: mujoco.MjModel, agent_body: int, height: int, width: int, camera: str) -> None:
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; valid: {', '.join(repr(c) for c in CAMERAS)}")
        self._model, self._agent_body, self._size, self._camera_name = model, agent_body, (height, width), camera
        self._renderer: mujoco.Renderer | None = None
        self._camera: mujoco.MjvCamera | str = camera

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """An (height, width, 3) uint8 RGB image of ``data``'s state."""
        if self._renderer is None:
            self._renderer = offscreen_renderer(self._model, *self._size)
            if self._camera_name == "track":
                cam = mujoco.MjvCamera()
                cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
                cam.trackbodyid = self._agent_body
                cam.distance, cam.elevation, cam.azimuth = 3.5, -50.0, 90.0
                self._camera = cam
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        """Free the OpenGL context (a later render makes a new one)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
