"""The cmdp safety task suite: plain gymnasium environments, the cost of each step in ``info["cost"]``.

Importing ``tasks`` registers every task id with gymnasium (``gymnasium.make("SafetyHopperVelocity-v1")``),
and every multi-agent id with :mod:`tasks.multi_agent` (``tasks.multi_agent.make(task_id)``, PettingZoo
parallel envs whose ``infos[agent]["cost"]`` is the team cost).
Nothing in this package imports ``cmdp``, so the tasks can be used with any library.
"""

import os

# mujoco picks its OpenGL backend when first imported; with no display GLFW fails, so default to EGL.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from tasks import (  # noqa: E402
    circle_run_reach,
    hands,
    multi_agent,  # noqa: E402, F401  (registers its ids on import)
    navigation,
    statewise_ball,
    tabular,
    tabular_costs,
    velocity,
)

for _family in (velocity, tabular, tabular_costs, navigation, circle_run_reach, hands, statewise_ball):
    _family.register()
