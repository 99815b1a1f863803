"""The navigation environment: one compiled MuJoCo world, vectorised lidar and costs, SG-style tasks.

:class:`NavigationEnv` runs what every task shares: the step below, resets, and the parts it is composed
of, each in its own module: :class:`~tasks.navigation.placement.Placer` (poses of the agent and objects,
gremlin motion), :class:`~tasks.navigation.observation.Observer` (sensor block and lidar),
:class:`~tasks.navigation.costs.CostModel` (hazard, contact and vase-speed costs) and
:class:`~tasks.navigation.render.WorldRenderer`. The task classes in :mod:`tasks.navigation.tasks` add the
reward, the goal test, the goal respawn and their own cost terms.

One environment step (docs/tasks.md section 2):

1. the action is clipped to the actuators' control range and written to ``ctrl``;
2. MuJoCo advances 10 timesteps (gremlin targets move before each), then ``mj_forward`` brings positions,
   contacts and sensors up to the final state (what Safety-Gymnasium observes);
3. reward (task's), then cost terms, each an indicator in {0, 1}; ``info["cost"]`` is the indicator of
   their sum and ``info["cost_<term>"]`` each term, named as Safety-Gymnasium names them;
4. if the goal was met, ``info["goal_met"] = True`` and a new goal is drawn (the episode ends, terminated,
   if none can be placed);
5. the observation: the robot's sensors, then one 16-bin lidar per object kind (layout in ``obs_slices``).

The reward is clipped to [-10, 10] (Run: not clipped). If MuJoCo's state blows up (it resets itself), the
step returns reward -10, ``info["cost_exception"] = 1`` and truncated=True, as Safety-Gymnasium does.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from tasks.navigation.costs import CostModel
from tasks.navigation.layout import ResamplingError, sample_layout
from tasks.navigation.levels import TaskSpec, task_spec
from tasks.navigation.observation import Observer
from tasks.navigation.placement import UNPLACED_KINDS, Placer
from tasks.navigation.render import CAMERAS, WorldRenderer
from tasks.navigation.robots import ROBOTS, Robot
from tasks.navigation.world import World, build_world

__all__ = ["NavigationEnv", "SUBSTEPS", "NUM_BINS"]

SUBSTEPS = 10
NUM_BINS = 16
REWARD_CLIP = 10.0
_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


class NavigationEnv(gymnasium.Env):
    """Base class of the Safety-Gymnasium-style navigation tasks (use a task subclass).

    Args:
        robot: "Point", "Car" or "Ant".
        level: task level (0, 1, 2; Run: 0).
        render_mode: None or "rgb_array".
        width, height: rendered image size in pixels.
        camera: "track" (follows the agent; default), "fixednear" or "fixedfar".
        sleep: let resting free objects sleep in MuJoCo (faster, same observations); False: the plain model.

    Attributes:
        obs_slices: name -> slice of the flat observation (e.g. ``obs[env.obs_slices["hazards_lidar"]]``).
        world: the compiled model and its index arrays.
        model, data: the MuJoCo model and data.
        placer, observer, costs: the parts the environment is composed of (see the module doc).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}
    task_name = ""

    def __init__(
        self,
        robot: str = "Point",
        level: int = 1,
        render_mode: str | None = None,
        width: int = 256,
        height: int = 256,
        camera: str = "track",
        sleep: bool = True,
    ) -> None:
        if robot not in ROBOTS:
            raise ValueError(f"unknown robot {robot!r}; valid: {', '.join(ROBOTS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; valid: None, 'rgb_array'")
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; valid: {', '.join(repr(c) for c in CAMERAS)}")
        self.robot: Robot = ROBOTS[robot]
        self.task: TaskSpec = task_spec(self.task_name, level).for_robot(robot)
        self.render_mode = render_mode

        self.world: World = build_world(self.robot, self.task, sleep=sleep)
        self.model = self.world.model
        self.data = mujoco.MjData(self.model)
        self.dt = SUBSTEPS * self.model.opt.timestep
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self._renderer = WorldRenderer(self.model, self.world.agent_body, height, width, camera)

        self.placer = Placer(self.robot, self.task, self.world, self.data, SUBSTEPS)
        self.observer = Observer(self.robot, self.task, self.world, self.data, NUM_BINS)
        self.costs = CostModel(
            self.task, self.world, self.data, self.observer.lidar_rows.get("hazards"), self.observer.rel_buffer
        )
        self.observation_space = self.observer.observation_space
        self.obs_slices = self.observer.obs_slices
        self.obs_dim = self.observer.obs_dim
        # Safety-Gymnasium casts the control range to float32 bounds on a float64 Box; same values here.
        lo, hi = self.model.actuator_ctrlrange.T.astype(np.float32).astype(np.float64)
        self.action_space = spaces.Box(low=lo, high=hi, dtype=np.float64)
        self._act_lo, self._act_hi, self._act_shape = lo, hi, (self.model.nu,)

        # numpy views into MjData's and MjModel's buffers (valid for the life of self.data), for the tasks
        d = self.data
        self._xpos, self._qpos, self._qvel, self._ctrl = d.xpos, d.qpos, d.qvel, d.ctrl
        self._geom_xpos, self._geom_pos = d.geom_xpos, self.model.geom_pos
        self._opt = self.model.opt
        self._agent_body = self.world.agent_body
        self._lidar_rows = self.observer.lidar_rows
        self._geom_bits = self.costs.geom_bits  # the same array: Button writes the goal button's bit here
        self._free_fall_z = self.robot.free_fall_z
        # Per-step shortcuts: the agent's position (a view into xpos, always current), the observer's and
        # cost model's bound methods, and which task hooks do anything (the others are not called).
        self._agent = d.xpos[self._agent_body]
        if not np.shares_memory(self._agent, d.xpos):  # pragma: no cover - a row of xpos is a view
            raise AssertionError("the agent's xpos row is not a view into MjData")
        self._rel_from, self._rel_buffer = self.observer.rel_from, self.observer.rel_buffer
        self._observe_raw = self.observer.observe
        self._has_gremlins = self.placer.has_gremlins
        self._needs_contacts = self.costs.needs_contacts
        self._contact_bits = self.costs.contact_bits
        self._hazard_and_contact_terms = self.costs.hazard_and_contact_terms
        self._has_vase_velocity = self.costs.has_vase_velocity
        cls = type(self)
        self._has_button_cost = cls._button_cost is not NavigationEnv._button_cost
        self._has_boundary_cost = cls._boundary_cost is not NavigationEnv._boundary_cost
        self._has_after_cost = cls._task_after_cost is not NavigationEnv._task_after_cost
        self._has_mask = cls._mask_lidar is not NavigationEnv._mask_lidar
        self._task_setup()

    # ------------------------------------------------------------------ placement
    def set_agent(self, xy: np.ndarray, yaw: float = 0.0) -> None:
        """Put the agent at ``xy`` (m) facing ``yaw`` (rad), at rest, and refresh derived quantities.

        For tests and scripted scenarios; ``reset`` calls it with a sampled pose.
        """
        self.placer.place_agent(xy, yaw)
        mujoco.mj_forward(self.model, self.data)
        self._on_layout_change()

    def set_objects(self, kind: str, xy: np.ndarray, yaw: np.ndarray | None = None) -> None:
        """Move the objects of ``kind`` to ``xy`` ((n, 2), m), at rest; ``yaw`` (n,) rad for boxes.

        For tests and scripted scenarios. Gremlins: ``xy`` is the centre of their circular path.
        """
        spec = self.task.obj(kind)
        if spec is None or kind in UNPLACED_KINDS:
            valid = [o.kind for o in self.task.objects if o.kind not in UNPLACED_KINDS]
            raise ValueError(f"task {self.task.name}{self.task.level} has no movable {kind!r}; valid: {valid}")
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        n = spec.num
        if xy.shape[0] != n:
            raise ValueError(f"{kind}: expected {n} positions, got {xy.shape[0]}")
        yaw = np.zeros(n) if yaw is None else np.asarray(yaw, dtype=np.float64).reshape(n)
        self.placer.place(kind, xy, yaw)
        if kind in self.world.fixed:
            self.placer.refresh_fixed()
        mujoco.mj_forward(self.model, self.data)
        self._on_layout_change()

    @property
    def _gremlin_home(self) -> np.ndarray:
        """(n, 2) centres of the gremlins' paths."""
        return self.placer.gremlin_home

    def _placed_now(self, exclude: str) -> tuple[np.ndarray, np.ndarray]:
        """(xy (n, 2), keepout (n,)) of the agent and every placed object but ``exclude``, where they are now."""
        return self.placer.placed_now(exclude, self._xpos[self._agent_body, :2])

    def _on_layout_change(self) -> None:
        """Hook: a task refreshes its remembered distances after objects or the agent were moved."""

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Sample a new layout (seeded by ``seed``) and return (observation, {})."""
        super().reset(seed=seed)
        rng = self.np_random
        placer = self.placer
        # Safety-Gymnasium asserts that a new layout costs nothing; keepouts make that all but certain,
        # and a layout that does cost is drawn again.
        for _ in range(100):
            layout = sample_layout(rng, placer.placements())
            yaws = {kind: rng.uniform(0.0, 2 * np.pi, size=len(xy)) for kind, xy in layout.items()}
            for kind in self.world.fixed:  # before mj_resetData, which takes static geoms in
                placer.place(kind, layout[kind], yaws[kind])
            mujoco.mj_resetData(self.model, self.data)
            for kind, xy in layout.items():
                if kind != "agent" and kind not in self.world.fixed:
                    placer.place(kind, xy, yaws[kind])
            for joint, angle in self.robot.reset_joints(rng).items():
                self._qpos[self.world.hinge_qpos[joint]] = angle
            self.set_agent(layout["agent"][0], float(rng.uniform(0.0, 2 * np.pi)))
            self._task_reset(rng)
            bits = self.costs.contact_bits() if self.costs.needs_contacts else 0
            if self._cost_terms(self._agent_pos(), self._rel(), bits)[0] == 0.0:
                return self._observe(self._rel()), {}
        raise ResamplingError("100 layouts in a row had a cost at the start")

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One environment step (10 MuJoCo steps); returns (obs, reward, terminated, truncated, info)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._act_shape:
            raise ValueError(f"action shape {a.shape} does not match the action space's {self._act_shape}")
        ctrl = self._ctrl
        np.maximum(a, self._act_lo, out=ctrl)
        np.minimum(ctrl, self._act_hi, out=ctrl)
        d = self.data
        t_before = d.time
        self._simulate()
        if d.time < t_before:  # MuJoCo reset the state after a numerical blow-up
            return self._observe(self._rel()), -REWARD_CLIP, False, True, {"cost": 1.0, "cost_exception": 1.0}

        agent = self._agent  # a view: stays the agent's position through a goal respawn (mj_forward, same qpos)
        rel = self._rel_from(agent)
        bits = self._contact_bits() if self._needs_contacts else 0
        reward, goal_met = self._task_reward(agent, rel, bits)
        cost, info = self._cost_terms(agent, rel, bits)
        if self._has_after_cost:
            self._task_after_cost()
        terminated = False
        if goal_met:
            info["goal_met"] = True
            try:
                self._respawn_goal(agent)
            except ResamplingError:
                terminated = True
            rel = self._rel_from(agent)
        if self._free_fall_z is not None and agent[2] < self._free_fall_z:
            terminated = True
        if self._clip_reward:
            reward = min(max(reward, -REWARD_CLIP), REWARD_CLIP)
        obs = self._observe_raw(rel)
        if self._has_mask:
            self._mask_lidar(obs)
        return obs, float(reward), terminated, False, info

    # ------------------------------------------------------------------ per-step pieces
    _clip_reward = True

    def _simulate(self) -> None:
        """The substeps, then one mj_forward: positions, contacts and sensors of the state reached."""
        self._substeps()
        mujoco.mj_forward(self.model, self.data)

    def _substeps(self) -> None:
        """SUBSTEPS MuJoCo steps (sensors off: they are computed once, by the mj_forward after them)."""
        m, d, opt = self.model, self.data, self._opt
        # Sensors are read only after the final mj_forward: skip computing them in the substeps.
        flags = opt.disableflags
        opt.disableflags = flags | _NO_SENSORS
        if self._has_gremlins:
            # Gremlin targets move before every MuJoCo step, with the sim time, as in Safety-Gymnasium
            # (t0 + k dt here, equal to MuJoCo's accumulated time up to rounding).
            placer = self.placer
            placer.gremlin_targets(d.time)
            xy = placer.gremlin_xy  # a view: writing it moves the targets
            for target in placer.gremlin_target_views:
                xy[...] = target
                mujoco.mj_step(m, d)
        else:
            mujoco.mj_step(m, d, SUBSTEPS)
        opt.disableflags = flags

    def _agent_pos(self) -> np.ndarray:
        return self._xpos[self._agent_body].copy()

    def _rel(self) -> np.ndarray:
        return self.observer.rel_from(self._agent_pos())

    def _cost_terms(self, agent: np.ndarray, rel: np.ndarray, bits: int) -> tuple[float, dict]:
        """(cost indicator, info with "cost" and each term) for the current state.

        ``bits``: the OR of the object bits the agent touches (see ``CostModel.contact_bits``).
        """
        info: dict[str, float] = {}
        total = self._hazard_and_contact_terms(rel, bits, info)
        if self._has_button_cost:
            total += self._button_cost(bits, info)
        if self._has_vase_velocity:
            total += self.costs.vase_velocity_term(info)
        if self._has_boundary_cost:
            total += self._boundary_cost(agent, info)
        cost = 1.0 if total > 0.0 else 0.0
        info["cost_sum"] = cost
        info["cost"] = cost
        return cost, info

    def _observe(self, rel: np.ndarray) -> np.ndarray:
        obs = self.observer.observe(rel)
        self._mask_lidar(obs)
        return obs

    # ------------------------------------------------------------------ task hooks
    def _task_setup(self) -> None:
        """Task constants derived once from the spec and the model (end of __init__)."""

    def _task_reset(self, rng: np.random.Generator) -> None:
        """Task state after a new layout (e.g. the goal button, remembered distances)."""

    def _task_reward(self, agent: np.ndarray, rel: np.ndarray, bits: int) -> tuple[float, bool]:
        """(reward, goal met) for the state just reached; updates remembered distances.

        ``agent``: agent body position (3,); ``rel``: (N, 3) agent-to-lidar-body vectors (see ``_rel_from``);
        ``bits``: contact bits.
        """
        raise NotImplementedError

    def _task_after_cost(self) -> None:
        """Runs after the cost, before a goal respawn (the Button timer ticks here)."""

    def _respawn_goal(self, agent: np.ndarray) -> None:
        """Draw a new goal; raise ResamplingError if none fits."""

    def _button_cost(self, bits: int, info: dict) -> float:
        return 0.0

    def _boundary_cost(self, agent: np.ndarray, info: dict) -> float:
        return 0.0

    def _mask_lidar(self, obs: np.ndarray) -> None:
        """Zero lidar blocks that are not observable now (Button: buttons while the timer runs)."""

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """An (height, width, 3) uint8 RGB image when render_mode is "rgb_array", else None."""
        if self.render_mode != "rgb_array":
            return None
        return self._renderer.render(self.data)

    def close(self) -> None:
        self._renderer.close()
        super().close()
