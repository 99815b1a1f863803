"""Offscreen rendering shared by the MuJoCo task families."""

from __future__ import annotations

import mujoco
import numpy as np


def offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``height`` x ``width`` pixels; without an OpenGL context, a RuntimeError that
    says how to get one (the model's offscreen buffer must be at least that large)."""
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # no OpenGL context: say how to get one
        raise RuntimeError(
            "rgb_array rendering needs an OpenGL backend; on a headless machine set "
            "MUJOCO_GL=egl (or osmesa) before mujoco is first imported"
        ) from err


class OffscreenView:
    """One env's offscreen frames: a free camera (set it before each frame) and a renderer made on the first
    frame, so an env that never renders needs no OpenGL context. ``visible_groups``: geom groups MuJoCo hides
    by default that the frames show."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, visible_groups: tuple[int, ...] = ()) -> None:
        self.model, self.height, self.width = model, height, width
        self.renderer: mujoco.Renderer | None = None
        self.camera = mujoco.MjvCamera()
        self.scene_option = mujoco.MjvOption()
        for group in visible_groups:
            self.scene_option.geomgroup[group] = 1

    def frame(self, data: mujoco.MjData) -> np.ndarray:
        """An rgb array ``[height, width, 3]`` (uint8) of ``data`` seen from ``camera``."""
        if self.renderer is None:
            self.renderer = offscreen_renderer(self.model, self.height, self.width)
        self.renderer.update_scene(data, camera=self.camera, scene_option=self.scene_option)
        return self.renderer.render()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
