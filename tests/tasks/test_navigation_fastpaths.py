"""The per-step fast paths of the navigation environment against plain, independent computations.

The step reuses buffers made once (the agent-to-object vectors, the gremlins' targets, the lidar's scratch)
and replaces small numpy calls by a gather and a Python loop (contact bits) or fixed views (the hazard test).
Each test below recomputes the same quantity the direct way, from MuJoCo's data, and asks for equality to
the last bit where the arithmetic is the same, or for the same indicator.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from tasks.navigation.costs import AGENT, BUTTON, GOAL_BUTTON, GREMLIN, PILLAR, VASE
from tasks.navigation.tasks import ButtonEnv, GoalEnv, PushEnv

_KIND_BIT = {"vases": VASE, "pillars": PILLAR, "gremlins": GREMLIN}


def _reference_contact_bits(env) -> int:
    """OR of the bits of every object in contact with the robot, one contact at a time, from geom ids."""
    owner = {}
    for kind, bit in _KIND_BIT.items():
        for g in env.world.geoms.get(kind, []):
            owner[int(g)] = bit
    if "buttons" in env.world.geoms:
        for i, g in enumerate(env.world.geoms["buttons"]):
            owner[int(g)] = GOAL_BUTTON if i == env.goal_button else BUTTON
    bits = 0
    for i in range(env.data.ncon):
        g1, g2 = (int(g) for g in env.data.contact.geom[i])
        if env.world.agent_geom_mask[g1] or env.world.agent_geom_mask[g2]:
            bits |= AGENT | owner.get(g1, 0) | owner.get(g2, 0)
    return bits


@pytest.mark.parametrize(("cls", "robot", "level"), [(GoalEnv, "Point", 2), (ButtonEnv, "Car", 1), (PushEnv, "Car", 2)])
def test_contact_bits_match_a_loop_over_contacts(cls, robot: str, level: int) -> None:
    """Fails if the gathered loop drops a contact, mixes up a pair's two geoms or ORs in a contact without
    the robot (e.g. a vase on the floor: its VASE bit would cost)."""
    env = cls(robot=robot, level=level)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    touch = [k for k in ("vases", "pillars", "gremlins", "buttons") if k in env.world.geoms]
    touching = 0
    for t in range(120):
        if t % 10 == 0:  # against an object: its contact bit
            kind = touch[(t // 10) % len(touch)]
            target = env.data.geom_xpos[env.world.geoms[kind][0], :2]
            env.set_agent(target + np.array([0.17, 0.0]), float(rng.uniform(0, 2 * np.pi)))
        env.step(rng.uniform(env.action_space.low, env.action_space.high))
        got = env.costs.contact_bits()
        assert got == _reference_contact_bits(env), t
        touching += got != 0
    assert touching >= 5  # the test saw contacts with the robot


@pytest.mark.parametrize("level", [1, 2])
def test_hazard_term_matches_world_distances(level: int) -> None:
    """Fails if the fixed views read other rows than the hazards' (e.g. the goal's or the vases'), or if
    the indicator is not 'some hazard's xy distance below its size'; also checks the path for a ``rel`` that
    is not the observer's buffer."""
    env = GoalEnv(robot="Point", level=level)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    size = env.task.obj("hazards").size
    hazards = env.world.geoms["hazards"]
    seen = set()
    for t in range(200):
        if t % 4 == 0:  # near a hazard's rim, inside or outside
            h = env.data.geom_xpos[hazards[int(rng.integers(len(hazards)))], :2]
            r = size * rng.uniform(0.5, 1.5)
            phi = rng.uniform(0, 2 * np.pi)
            env.set_agent(h + r * np.array([np.cos(phi), np.sin(phi)]), float(rng.uniform(0, 2 * np.pi)))
        _, _, _, _, info = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        agent = env.data.xpos[env.world.agent_body]
        d = [np.hypot(*(env.data.geom_xpos[g, :2] - agent[:2])) for g in hazards]
        want = 1.0 if min(d) < size else 0.0
        assert info["cost_hazards"] == want, t
        rel = env.observer.rel_from(agent.copy())
        other: dict[str, float] = {}
        env.costs.hazard_and_contact_terms(rel.copy(), 0, other)  # not the buffer: the slicing path
        assert other["cost_hazards"] == want
        seen.add(want)
    assert seen == {0.0, 1.0}


def test_rel_from_is_the_plain_formula_in_one_reused_buffer() -> None:
    """Fails if the flat subtract of the repeated agent misaligns rows and columns, or the z column is not
    -a_z; the buffer is documented as overwritten by the next call (the step never keeps it)."""
    env = PushEnv(robot="Car", level=2)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(20):
        env.step(rng.uniform(env.action_space.low, env.action_space.high))
        agent = env.data.xpos[env.world.agent_body].copy()
        want = env.data.geom_xpos[env.observer.lidar_geoms] - agent
        want[:, 2] = -agent[2]
        got = env.observer.rel_from(agent)
        np.testing.assert_array_equal(got, want)
        assert got is env.observer.rel_buffer
        assert env.observer.rel_from(agent + 1.0) is got  # overwritten in place


def test_gremlin_targets_match_the_formula() -> None:
    """Fails if the buffered targets differ from home + travel * (sin t, cos t) at t = t0 + k dt by a bit,
    or if the per-substep views are not the buffer's rows."""
    env = ButtonEnv(robot="Point", level=2)
    env.reset(seed=4)
    placer = env.placer
    travel = env.task.gremlin_travel
    for t0 in (0.0, 0.02, 1.2345, 17.5):
        t = t0 + np.arange(10) * env.model.opt.timestep
        wave = np.stack([np.sin(t), np.cos(t)], axis=1) * travel
        want = placer.gremlin_home[None, :, :] + wave[:, None, :]
        got = placer.gremlin_targets(t0)
        np.testing.assert_array_equal(got, want)
        for k, view in enumerate(placer.gremlin_target_views):
            np.testing.assert_array_equal(view, want[k])


@pytest.mark.parametrize(("cls", "robot", "level"), [(GoalEnv, "Point", 1), (ButtonEnv, "Point", 1)])
def test_step_returns_fresh_observations_and_infos(cls, robot: str, level: int) -> None:
    """Fails if a step hands out one of the environment's reused buffers: a kept observation or info would
    change under the caller at the next step (a rollout buffer would then hold one state many times)."""
    env = cls(robot=robot, level=level)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(5)
    kept = [(obs, obs.copy(), {})]
    for _ in range(30):
        obs, _, _, _, info = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        kept.append((obs, obs.copy(), dict(info)))
    for obs, snapshot, _ in kept:
        np.testing.assert_array_equal(obs, snapshot)
    assert len({id(o) for o, _, _ in kept}) == len(kept)
    assert not any(np.shares_memory(o, env.observer.rel_buffer) for o, _, _ in kept)


def test_sensor_block_is_copied_not_viewed() -> None:
    """The Point's sensor block is one slice copy from sensordata: the observation must not alias MuJoCo's
    buffer (it would change at the next mj_forward)."""
    env = GoalEnv(robot="Point", level=1)
    obs, _ = env.reset(seed=6)
    assert not np.shares_memory(obs, env.data.sensordata)
    np.testing.assert_array_equal(obs[:12], env.data.sensordata[:12])
    before = obs.copy()
    mujoco.mj_step(env.model, env.data, 5)
    np.testing.assert_array_equal(obs, before)
