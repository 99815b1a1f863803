"""The pseudo-lidar against a scalar, one-object-at-a-time transcription of docs/tasks.md 2.2."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from tasks.navigation.lidar import LidarIndex, pseudo_lidar
from tasks.navigation.objects import geom_names
from tasks.navigation.tasks import ButtonEnv, CircleEnv, GoalEnv, PushEnv


def reference_lidar(positions: list[np.ndarray], agent_pos, agent_mat, n: int = 16, max_dist: float = 3.0):
    """Loop over objects: ego vector, bin, linear reading, aliasing into the neighbours, max per bin."""
    out = [0.0] * n
    for p in positions:
        world = [p[0] - agent_pos[0], p[1] - agent_pos[1], 0.0 - agent_pos[2]]
        ego = [sum(world[j] * agent_mat[j][c] for j in range(3)) for c in range(2)]
        dist = math.hypot(ego[0], ego[1])
        angle = math.atan2(ego[1], ego[0]) % (2 * math.pi)
        size = 2 * math.pi / n
        b = int(angle / size)
        alias = (angle - b * size) / size
        s = max(0.0, max_dist - dist) / max_dist
        out[b] = max(out[b], s)
        out[(b + 1) % n] = max(out[(b + 1) % n], alias * s)
        out[(b - 1) % n] = max(out[(b - 1) % n], (1 - alias) * s)
    return np.array(out)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q / np.linalg.norm(q))
    return m.reshape(3, 3)


def test_vectorised_lidar_matches_the_scalar_loop() -> None:
    rng = np.random.default_rng(0)
    for _ in range(100):
        groups = [int(k) for k in rng.integers(1, 6, size=int(rng.integers(1, 5)))]
        pos = rng.uniform(-3, 3, size=(sum(groups), 3))
        agent = rng.uniform(-1, 1, size=3)
        mat = random_rotation(rng)
        rel = pos - agent
        rel[:, 2] = -agent[2]
        got = pseudo_lidar(rel, mat, LidarIndex(groups), 3.0)
        want, k = [], 0
        for g in groups:
            want.append(reference_lidar(list(pos[k : k + g]), agent, mat.tolist()))
            k += g
        np.testing.assert_allclose(got, np.concatenate(want), atol=1e-12)


def test_aliasing_and_max_by_hand() -> None:
    index = LidarIndex([1])
    eye = np.eye(3)
    # straight ahead at 1 m: bin 0 reads 2/3, alias 0 puts all of it into bin 15 and nothing into bin 1
    out = pseudo_lidar(np.array([[1.0, 0.0, 0.0]]), eye, index, 3.0)
    assert out[0] == pytest.approx(2 / 3) and out[15] == pytest.approx(2 / 3) and out[1] == 0.0
    assert np.count_nonzero(out) == 2
    # 1.25 bins counter-clockwise at 1.5 m: bin 1 = 0.5, bin 2 = 0.25 * 0.5, bin 0 = 0.75 * 0.5
    th = 1.25 * 2 * np.pi / 16
    out = pseudo_lidar(np.array([[1.5 * np.cos(th), 1.5 * np.sin(th), 0.0]]), eye, index, 3.0)
    np.testing.assert_allclose(out[[0, 1, 2]], [0.375, 0.5, 0.125], atol=1e-12)
    assert np.count_nonzero(out) == 3
    # beyond max_dist: nothing; two objects in one bin: the nearer wins
    assert not pseudo_lidar(np.array([[0.0, 3.5, 0.0]]), eye, index, 3.0).any()
    two = LidarIndex([2])
    out = pseudo_lidar(np.array([[2.0, 0.01, 0.0], [1.0, 0.01, 0.0]]), eye, two, 3.0)
    assert out[0] == pytest.approx((3 - math.hypot(1.0, 0.01)) / 3)
    # a heading of +90 degrees turns a world +y object into bin 0; a tiny negative angle wraps to bin 15
    yaw90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert pseudo_lidar(np.array([[0.0, 1.0, 0.0]]), yaw90, index, 3.0)[0] == pytest.approx(2 / 3)
    out = pseudo_lidar(np.array([[1.0, -1e-17, 0.0]]), eye, index, 3.0)
    assert out.max() == pytest.approx(2 / 3) and np.isfinite(out).all()


def test_out_of_range_objects_leave_positive_zeros() -> None:
    """Beyond max_dist every bin an object touches reads +0.0, never -0.0 or less.

    Fails if the reading is not clamped at 0 before the aliasing weights: an object exactly on a bin edge
    (alpha = 0) would give alpha * reading = -0.0, and the max into the zero-filled output keeps -0.0 (the
    observation's bytes would change, though it compares equal).
    """
    eye = np.eye(3)
    index = LidarIndex([3, 2])
    rel = np.array([[3.5, 0.0, -0.1], [0.0, -4.0, -0.1], [-5.0, 0.0, -0.1], [7.0, 0.0, -0.1], [0.0, 3.0, -0.1]])
    out = pseudo_lidar(rel, eye, index, 3.0)
    assert out.shape == (32,)
    assert not out.any() and not np.signbit(out).any()
    # one object in range among out-of-range ones of the same group: only its three bins are set
    rel[1] = [0.0, 1.5, -0.1]
    out = pseudo_lidar(rel, eye, index, 3.0)
    assert np.flatnonzero(out).tolist() == [3, 4] and not np.signbit(out).any()
    np.testing.assert_allclose(out[[3, 4]], [0.5, 0.5], atol=1e-12)


def _named_positions(env, names: list[str]) -> list[np.ndarray]:
    """Objects' positions by geom name (a free object's geom sits at its body's origin)."""
    ids = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    assert min(ids) >= 0, names
    return [env.data.geom_xpos[i].copy() for i in ids]


@pytest.mark.parametrize(
    ("cls", "robot", "level"),
    [(GoalEnv, "Point", 2), (GoalEnv, "Car", 2), (GoalEnv, "Ant", 1), (PushEnv, "Car", 2)]
    + [(ButtonEnv, "Point", 2), (CircleEnv, "Car", 1)],
)
def test_environment_lidar_blocks_match_the_reference(cls, robot: str, level: int) -> None:
    env = cls(robot=robot, level=level)
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    agent = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "agent")
    max_dist = 6.0 if cls is CircleEnv else 3.0
    for step in range(30):
        obs, _, terminated, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        if step % 10 != 9:
            continue
        pos, mat = env.data.xpos[agent], env.data.xmat[agent].reshape(3, 3).tolist()
        for kind in env.task.lidar_kinds:
            names = geom_names(kind, env.task.obj(kind).num)
            want = reference_lidar(_named_positions(env, names), pos, mat, max_dist=max_dist)
            if kind == "buttons" and env.button_timer != 0:
                want[:] = 0.0
            np.testing.assert_allclose(obs[env.obs_slices[f"{kind}_lidar"]], want, atol=1e-12, err_msg=kind)
        if terminated:
            break
