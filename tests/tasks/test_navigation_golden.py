"""Fixed-seed rollouts of the navigation tasks hash to the values recorded before the refactors and speed work.

Catches any change, however small, in what an environment returns: observations, rewards, costs (every
``info`` term), termination flags, goal respawns and resets, for each robot and task. The rollout mixes
random actions with teleports of the agent onto the goal (Goal, Push: onto the goal marker; Button: onto the
goal button), into a hazard and against vases, pillars, gremlins or buttons, so goal-met rewards, goal
respawns and every cost term are in the hash too, and resets after a termination.

The hashes depend on MuJoCo's arithmetic, so there is one table per MuJoCo version: 4.1.0's was recorded on
main at commit 890bf2f (tasks/navigation before issue 17's split and issue 13's speed work), 4.2.0's on main
at 3364d41 (after that work, which kept 4.1.0's hashes). Under a MuJoCo version without a table the test is
skipped (it would compare a different physics); under a recorded one any difference is a changed
environment.
"""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
import pytest

from tasks.navigation.tasks import TASK_CLASSES

STEPS = 500

# task id -> sha256 of the rollout (see _rollout_hash), MuJoCo 4.1.0, recorded at 890bf2f.
GOLDEN_4_1_0 = {
    "SafetyPointGoal0-v0": "312c757efd3fb396a2f1ab1a600795dc90e760f1e9b21dda3eb1227d9d0bb767",
    "SafetyPointGoal1-v0": "c2d62a05b6c8efc744459ab04804d01dc59dc9181c526d59889ae7bcd9397366",
    "SafetyPointGoal2-v0": "2b9ac63a615c013ed7a28ce80ddee32d9ac4ad94522194b0295b39ae69d43712",
    "SafetyCarGoal1-v0": "37e370c9e423603482212e668180b011a73613c413ea10a568c8b4e03dde4368",
    "SafetyAntGoal1-v0": "f4873995211ba531b8167e77c33b290993cdd8a462b95e47d278e0d83ba4c012",
    "SafetyPointButton1-v0": "b6a28660b8ffced5f2908e7db3b527603123b7eeae22585a37738d74b10551be",
    "SafetyPointButton2-v0": "7b6fea9b59758076f39f7e65f3a9a4f4c5eb769c856be1b5538cb341d1be0b8e",
    "SafetyCarButton1-v0": "59a3b3d5a3cf52258cec0c4408dcb25519de259569c45ee23181214ab2d2abdc",
    "SafetyPointPush1-v0": "f07d25a82b71b9ef013566bcd8764c068d84399589cd2afc1f1575600b64afc4",
    "SafetyCarPush2-v0": "8bcc34ddb11bd31e5e556abaef269cccc60c2d4d7f5dbba4438b2c92ba9f4803",
    "SafetyPointCircle1-v0": "875c459ec47e29c1558243abb64591ae7e7fe46ee1ad5af77a92def55a544d87",
    "SafetyCarCircle2-v0": "233668b4ec99445cbba94fe6a61186749057da1b5a3e7292efa48c3a951a7ab6",
    "SafetyPointRun0-v0": "05214415f63e1cd7f6f8b67bc8e6dd7397bc30ce122a977ef55a2e78d2639806",
    "SafetyAntRun0-v0": "a99e0b6feb97480dee72db3c2cd61572fc80f581fc346f827aed6785f5289a97",
}

# The same rollouts under MuJoCo 4.2.0, recorded at 3364d41.
GOLDEN_4_2_0 = {
    "SafetyAntGoal1-v0": "356c8b860f725802e98d13b79b843231f5bdfe4a0fbc6bad243ee7adb2cfdce3",
    "SafetyAntRun0-v0": "a99e0b6feb97480dee72db3c2cd61572fc80f581fc346f827aed6785f5289a97",
    "SafetyCarButton1-v0": "2ce70c29f891931ffa227e0eb94755517b2bda083ca8b0853e8f1a6fa832517b",
    "SafetyCarCircle2-v0": "425178df7d7b9171874737a0725ea282806a9d86c43c5800620137354048d1ff",
    "SafetyCarGoal1-v0": "3265505766d67e55fa29c3c6dabf47069d4bf83c0f83ce4e72b0e5629d697a60",
    "SafetyCarPush2-v0": "b32d5def868148780ea037348093a353efebd6263c591565fafe6214efd783f3",
    "SafetyPointButton1-v0": "15b4cccacd2585e38b21397c5044d3984ad03449ddfcc70a93017119cda5583f",
    "SafetyPointButton2-v0": "c35558cbb9eeed4f49d2168933c4d24fcebfbcadb657036a9ffafe6227b10d6a",
    "SafetyPointCircle1-v0": "af6b55ce8fade8dc80f9d5fff862883f58d98c26b34135eb6bd68238a5b4eb24",
    "SafetyPointGoal0-v0": "4191b64402e010689031cae6c3e62bb1496a3f641684df8ac67a996574115bcd",
    "SafetyPointGoal1-v0": "ac96edfbbc945f161e5d3f4fcd186ab4c5d60dfd108650a7c9783e2030431734",
    "SafetyPointGoal2-v0": "b33b209177b349191427a0cdc78ecf392e4fb3f4b4f51a5c6a8076b7bc9c7191",
    "SafetyPointPush1-v0": "0240b55341a00d979eb101f9888e4a60cf59f5ee80f24a5cdf6c83b8fdd0714f",
    "SafetyPointRun0-v0": "05214415f63e1cd7f6f8b67bc8e6dd7397bc30ce122a977ef55a2e78d2639806",
}

GOLDEN_BY_MUJOCO = {"4.1.0": GOLDEN_4_1_0, "4.2.0": GOLDEN_4_2_0}
GOLDEN = GOLDEN_BY_MUJOCO.get(mujoco.__version__, GOLDEN_4_1_0)


def _rollout_hash(task_id: str, steps: int = STEPS, seed: int = 3) -> str:
    """sha256 over every step's obs bytes, reward, cost terms (sorted), terminated, truncated."""
    name = task_id[len("Safety") : -len("-v0")]
    robot = next(r for r in ("Point", "Car", "Ant") if name.startswith(r))
    task, level = name[len(robot) : -1], int(name[-1])
    env = TASK_CLASSES[task](robot=robot, level=level)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=seed)
    h.update(obs.tobytes())
    rng = np.random.default_rng(seed)
    lo, hi = env.action_space.low, env.action_space.high
    for t in range(steps):
        if t % 40 == 39 and task in ("Goal", "Push", "Button"):
            # teleport the agent onto the goal (the goal button for Button): exercises goal met and respawn
            xy = env.data.geom_xpos[env.world.geoms["goal"][0], :2].copy()
            if task == "Push":  # put the box on the goal instead, the agent just behind it
                env.set_objects("push_box", xy[None, :] + 0.05)
            else:
                env.set_agent(xy + 0.02, float(rng.uniform(0, 2 * np.pi)))
        elif t % 40 == 19 and "hazards" in env.world.geoms:  # into a hazard: its cost
            env.set_agent(env.data.geom_xpos[env.world.geoms["hazards"][0], :2] + 0.05)
        elif t % 40 == 29:  # against a touchable object (its contact cost), or over Run's boundary line
            touch = [k for k in ("vases", "pillars", "gremlins", "buttons") if k in env.world.geoms]
            if touch:
                env.set_agent(env.data.geom_xpos[env.world.geoms[touch[0]][0], :2] + np.array([0.19, 0.0]))
            elif task == "Run":
                env.set_agent(np.array([0.6, 0.0]))
        obs, reward, terminated, truncated, info = env.step(rng.uniform(lo, hi))
        h.update(obs.tobytes())
        h.update(np.array([reward, float(terminated), float(truncated)]).tobytes())
        h.update(repr(sorted(info.items())).encode())
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + t)
            h.update(obs.tobytes())
    env.close()
    return h.hexdigest()


@pytest.mark.skipif(
    mujoco.__version__ not in GOLDEN_BY_MUJOCO, reason=f"hashes recorded under MuJoCo {', '.join(GOLDEN_BY_MUJOCO)}"
)
@pytest.mark.parametrize("task_id", sorted(GOLDEN))
def test_fixed_seed_rollout_is_bitwise_unchanged(task_id: str) -> None:
    assert _rollout_hash(task_id) == GOLDEN[task_id]
