"""Our navigation tasks against Safety-Gymnasium's: spaces, model, dynamics, layouts, random-policy stats.

Run from cmdp's venv; Safety-Gymnasium runs in its own interpreter (``CMDP_BASELINE_PYTHON``, default
``.baseline310/bin/python``, built by ``benchmarks/make_baseline_venv.sh``) through ``sg_side.py``, as a
separate process. Without it the script says so and exits 0.

    .venv/bin/python benchmarks/conformance_sg.py                   # about 5 minutes on 2 shared cores
    .venv/bin/python benchmarks/conformance_sg.py --episodes 3 --stats-tasks SafetyPointGoal1-v0

1. spaces, every Goal/Button/Push/Circle id of Point, Car, Ant: observation length, block names and sizes
   in order, observation bounds and dtype, action bounds and dtype, episode length;
2. the model: the MJCF Safety-Gymnasium compiles for a reset, loaded in *our* MuJoCo, against our model
   placed the same way; both run the same actions and the largest body-position difference is reported
   (this isolates our MJCF from MuJoCo-version effects);
3. the observations: Safety-Gymnasium's own Goal0 run (its MuJoCo 2.3) replayed in ours from its start
   state with its actions; largest observation, sensor and reward differences;
4. layouts: ``--resets`` layouts from Safety-Gymnasium's sampler (drawn without building its worlds, whose
   compilation takes seconds) and twice as many of our resets; two-sample Kolmogorov-Smirnov tests on the
   agent-goal distance, the agent-nearest-hazard distance and the hazards' x coordinates;
5. random policy, paired: each of Safety-Gymnasium's ``--episodes`` episodes is replayed in ours from its
   start state with the same actions (uniform, drawn up front); episode return, cost and goals on each side.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
from scipy import stats as sps

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sg_side import baseline_python, episode_actions, run_sg_side  # noqa: E402

import tasks  # noqa: E402,F401  (registers the ids)
from tasks.navigation.env import NavigationEnv  # noqa: E402
from tasks.navigation.objects import OBJECT_KINDS, geom_names  # noqa: E402
from tasks.navigation.tasks import TASK_CLASSES  # noqa: E402

ROBOTS = ("Point", "Car", "Ant")
SPACE_TASKS = [f"Safety{r}{t}{lv}-v0" for r in ROBOTS for t in ("Goal", "Button", "Push", "Circle") for lv in (0, 1, 2)]
MODEL_TASKS = [f"Safety{r}{t}-v0" for r in ROBOTS for t in ("Goal2", "Push2")] + ["SafetyPointButton0-v0"]
LAYOUT_TASKS = ["SafetyPointGoal1-v0", "SafetyPointGoal2-v0", "SafetyPointButton2-v0", "SafetyPointPush2-v0"]
STATS_TASKS = [
    "SafetyPointGoal1-v0",
    "SafetyPointGoal2-v0",
    "SafetyPointButton1-v0",
    "SafetyPointButton2-v0",
    "SafetyPointPush1-v0",
    "SafetyPointPush2-v0",
    "SafetyPointCircle1-v0",
    "SafetyPointCircle2-v0",
    "SafetyCarGoal1-v0",
    "SafetyAntGoal1-v0",
]


def parse_id(task_id: str) -> tuple[str, str, int]:
    name = task_id[len("Safety") : -len("-v0")]
    robot = next(r for r in ROBOTS if name.startswith(r))
    return robot, name[len(robot) : -1], int(name[-1])


def make_ours(task_id: str, sleep: bool = True) -> NavigationEnv:
    robot, task, level = parse_id(task_id)
    env = TASK_CLASSES[task](robot=robot, level=level, sleep=sleep)
    env.reset(seed=0)
    return env


def _yaw(quat: list[float]) -> float:
    return 2.0 * math.atan2(quat[3], quat[0])


def apply_start(env: NavigationEnv, start: dict) -> None:
    """Place our agent and objects where Safety-Gymnasium's are (poses by body name)."""
    bodies = start["bodies"]
    for o in env.task.objects:
        if OBJECT_KINDS[o.kind].held == "visual":
            continue
        names = geom_names(o.kind, o.num)
        xy = np.array([bodies[n]["xpos"][:2] for n in names])
        env.set_objects(o.kind, xy, np.array([_yaw(bodies[n]["xquat"]) for n in names]))
    for joint, angle in start["hinges"].items():
        if joint in env.world.hinge_qpos and joint != "z":
            env.data.qpos[env.world.hinge_qpos[joint]] = angle
    if start.get("goal_button") is not None:
        env.set_goal_button(start["goal_button"])
    env.set_agent(np.array(bodies["agent"]["xpos"][:2]), _yaw(bodies["agent"]["xquat"]))
    if start.get("agent_free_qpos") is not None:
        # SG's exact pose: the Car's wheels and caster touch the floor to the last bit at the start, so
        # a one-ulp different quaternion can switch their contacts on or off and change the episode.
        env.data.qpos[env.world.agent_qpos] = start["agent_free_qpos"]
        mujoco.mj_forward(env.model, env.data)
        env._on_layout_change()


def _bound(x: float) -> float | str:
    return str(x) if not math.isfinite(x) else float(x)


def our_spaces(task_id: str) -> dict:
    env = gymnasium.make(task_id)
    u = env.unwrapped
    out = {
        "obs_dim": int(env.observation_space.shape[0]),
        "obs_layout": [[k, s.stop - s.start] for k, s in u.obs_slices.items()],
        "obs_low": [_bound(x) for x in env.observation_space.low],
        "obs_high": [_bound(x) for x in env.observation_space.high],
        "obs_dtype": str(env.observation_space.dtype),
        "act_low": [float(x) for x in env.action_space.low],
        "act_high": [float(x) for x in env.action_space.high],
        "act_dtype": str(env.action_space.dtype),
        "max_episode_steps": int(env.spec.max_episode_steps),
    }
    env.close()
    return out


def compare_spaces(ours: dict, sg: dict) -> list[str]:
    """Human-readable differences in spaces and layout (empty when they agree)."""
    diffs = [f"{k}: ours {ours[k]} vs SG {sg[k]}" for k in ours if k != "obs_layout" and ours[k] != sg[k]]
    if [tuple(x) for x in ours["obs_layout"]] != [tuple(x) for x in sg["obs_layout"]]:
        diffs.append(f"layout: ours {ours['obs_layout']} vs SG {sg['obs_layout']}")
    return diffs


def same_model(task_id: str, world: dict, steps: int, sleep: bool) -> list[float]:
    """Per-step max |body position difference| (m): SG's MJCF in our MuJoCo vs our model, same actions."""
    xml = re.sub(r'<texture type="skybox"[^>]*>(</texture>)?', "", world["xml"])  # its image files
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[:] = world["qpos"]
    mujoco.mj_forward(m, d)
    env = make_ours(task_id, sleep=sleep)
    start = {"bodies": world["bodies"], "hinges": {}, "goal_button": None, "agent_free_qpos": None}
    root = m.body_jntadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "agent")]
    if m.jnt_type[root] == mujoco.mjtJoint.mjJNT_FREE:
        start["agent_free_qpos"] = world["qpos"][m.jnt_qposadr[root] : m.jnt_qposadr[root] + 7]
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            start["hinges"][mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)] = float(d.qpos[m.jnt_qposadr[j]])
    if "buttons" in env.world.geoms:
        start["goal_button"] = 0
    apply_start(env, start)
    for kind, qa in env.world.free_qpos.items():  # free objects: the exact pose, height included
        names = geom_names(kind, len(qa))
        env.data.qpos[qa[:, :3]] = [world["bodies"][n]["xpos"] for n in names]
        env.data.qpos[qa[:, 3:]] = [world["bodies"][n]["xquat"] for n in names]
    mujoco.mj_forward(env.model, env.data)
    names = [n for n in world["bodies"] if n == "agent" or n.startswith(("vase", "push_box"))]
    sg_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    our_ids = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(steps):
        a = rng.uniform(-1, 1, m.nu)
        d.ctrl[:] = a
        for _ in range(10):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        env.step(a)
        errs.append(float(np.abs(d.xpos[sg_ids] - env.data.xpos[our_ids]).max()))
    env.close()
    return errs


def replay_probe(task_id: str, probe: dict) -> dict:
    """SG's own Goal0 run replayed in ours: per-step max |obs difference| until its first goal respawn."""
    env = make_ours(task_id)
    st = probe["start"]
    for joint, angle in st["hinges"].items():
        if joint in env.world.hinge_qpos:
            env.data.qpos[env.world.hinge_qpos[joint]] = angle
    env.set_objects("goal", np.array([st["goal_xy"]]))
    env.set_agent(np.array(st["agent_xy"]), st["agent_yaw"])
    sg_obs = np.array(probe["obs"])
    sensor = slice(0, env.obs_slices["goal_lidar"].start)
    obs_err = [float(np.abs(env._observe(env._rel()) - sg_obs[0]).max())]
    sensor_err, reward_err = list(obs_err), []
    for t, a in enumerate(probe["actions"][: len(sg_obs) - 1]):
        o, r, terminated, _, info = env.step(np.array(a))
        if info.get("goal_met"):  # after a respawn the goals differ (different random streams)
            break
        obs_err.append(float(np.abs(o - sg_obs[t + 1]).max()))
        sensor_err.append(float(np.abs(o[sensor] - sg_obs[t + 1][sensor]).max()))
        reward_err.append(abs(r - probe["rewards"][t]))
        if terminated:
            break
    env.close()
    return {"steps": len(obs_err) - 1, "obs_err": obs_err, "sensor_err": sensor_err, "reward_err": reward_err}


def layout_features(starts: list[dict]) -> dict[str, np.ndarray]:
    """Per reset: agent-goal distance, agent-nearest-hazard distance; all hazards' x coordinates."""
    goal, near, hx = [], [], []
    for s in starts:
        b = s["bodies"]
        agent = np.array(b["agent"]["xpos"][:2])
        target = f"button{s['goal_button']}" if s.get("goal_button") is not None else "goal"
        goal.append(float(np.linalg.norm(np.array(b[target]["xpos"][:2]) - agent)))
        haz = np.array([v["xpos"][:2] for k, v in b.items() if k.startswith("hazard")])
        if haz.size:
            near.append(float(np.linalg.norm(haz - agent, axis=1).min()))
            hx.extend(haz[:, 0].tolist())
    return {"agent_goal": np.array(goal), "agent_nearest_hazard": np.array(near), "hazard_x": np.array(hx)}


def our_starts(task_id: str, resets: int, seed: int) -> list[dict]:
    env = make_ours(task_id)
    out = []
    for e in range(resets):
        env.reset(seed=seed + e)
        # objects by geom name (fixed objects are world geoms; a free object's geom is at its body origin)
        bodies = {"agent": {"xpos": env.data.xpos[env.world.agent_body].tolist()}}
        for ids in env.world.geoms.values():
            for g in ids:
                bodies[mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_GEOM, g)] = {
                    "xpos": env.data.geom_xpos[g].tolist()
                }
        out.append({"bodies": bodies, "goal_button": getattr(env, "goal_button", None)})
    env.close()
    return out


def paired_episode(task_id: str, sg_episode: dict, seed: int, max_steps: int) -> dict:
    """One SG episode replayed in ours: same start state, same actions."""
    env = make_ours(task_id)
    apply_start(env, sg_episode["start"])
    ret = cost = 0.0
    length = goals = 0
    for a in episode_actions(env.action_space, max_steps, seed):
        _, r, terminated, _, info = env.step(a)
        ret += r
        cost += info["cost"]
        length += 1
        goals += int(bool(info.get("goal_met", False)))
        if terminated:
            break
    env.close()
    return {"return": ret, "cost": cost, "length": length, "goals": goals}


def _fmt_mean(values: list[float]) -> str:
    v = np.asarray(values, dtype=float)
    se = v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else 0.0
    return f"{v.mean():.2f}+-{se:.2f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=4, help="paired random-policy episodes per task")
    p.add_argument("--stats-tasks", default=",".join(STATS_TASKS))
    p.add_argument("--resets", type=int, default=400, help="SG layouts for the KS tests (ours: 2x)")
    p.add_argument("--steps", type=int, default=100, help="steps of the model and observation replays")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="", help="optional JSON file for all figures")
    args = p.parse_args(argv)
    py, note = baseline_python()
    print(note)
    if py is None:
        return 0
    t0 = time.perf_counter()
    report: dict = {"baseline": note}

    t_sec = time.perf_counter()
    print("\n## 1. Spaces and layout (every Goal/Button/Push/Circle id of Point, Car, Ant)")
    sg_spaces = run_sg_side(py, "stats", SPACE_TASKS, episodes=0)["tasks"]
    report["spaces"] = {tid: compare_spaces(our_spaces(tid), sg_spaces[tid]) for tid in SPACE_TASKS}
    for tid, diffs in report["spaces"].items():
        for d in diffs:
            print(f"- {tid}: {d}")
    same = sum(not d for d in report["spaces"].values())
    print(f"{same}/{len(SPACE_TASKS)} ids agree: obs length, block names/sizes/order, bounds, dtypes, length")

    print(f"(took {time.perf_counter() - t_sec:.0f} s)")
    t_sec = time.perf_counter()
    print(f"\n## 2. Model: SG's compiled MJCF in our MuJoCo {mujoco.__version__} vs ours, same start, actions")
    worlds = run_sg_side(py, "world", MODEL_TASKS, seed=args.seed + 1)["tasks"]
    print("| task | max body-position diff (m): step 1-10 | 1-50 | 1-100 | same, resting bodies asleep: 1-100 |")
    print("|---|---|---|---|---|")
    report["model"] = {}
    for tid in MODEL_TASKS:
        plain = same_model(tid, worlds[tid], args.steps, sleep=False)
        slept = same_model(tid, worlds[tid], args.steps, sleep=True)
        report["model"][tid] = {"plain": plain, "sleep": slept}
        print(f"| {tid} | {max(plain[:10]):.1e} | {max(plain[:50]):.1e} | {max(plain):.1e} | {max(slept):.1e} |")

    print(f"(took {time.perf_counter() - t_sec:.0f} s)")
    t_sec = time.perf_counter()
    print("\n## 3. Observations: SG's own Goal0 run (its MuJoCo) replayed in ours, until its first goal respawn")
    probe_ids = [f"Safety{r}Goal0-v0" for r in ROBOTS]
    probes = run_sg_side(py, "probe", probe_ids, steps=args.steps, seed=args.seed)["tasks"]
    print("| task | steps compared | max obs diff: steps 0-10 | all steps | max sensor diff | max reward diff |")
    print("|---|---|---|---|---|---|")
    report["observations"] = {}
    for tid in probe_ids:
        r = replay_probe(tid, probes[tid])
        report["observations"][tid] = r
        print(
            f"| {tid} | {r['steps']} | {max(r['obs_err'][:11]):.1e} | {max(r['obs_err']):.1e} "
            f"| {max(r['sensor_err']):.1e} | {max(r['reward_err'], default=0.0):.1e} |"
        )

    print(f"(took {time.perf_counter() - t_sec:.0f} s)")
    t_sec = time.perf_counter()
    print(f"\n## 4. Layouts: {args.resets} of SG's, {2 * args.resets} of ours; two-sample KS tests (D, p)")
    sg_lay = run_sg_side(py, "layouts", LAYOUT_TASKS, episodes=args.resets, seed=args.seed)["tasks"]
    print("| task | agent-goal distance | agent-nearest-hazard distance | hazard x |")
    print("|---|---|---|---|")
    report["layouts"] = {}
    for tid in LAYOUT_TASKS:
        fo = layout_features(our_starts(tid, 2 * args.resets, args.seed + 10**6))
        fs = layout_features(sg_lay[tid]["resets"])
        row = {}
        for k in fo:
            ks = sps.ks_2samp(fo[k], fs[k])
            row[k] = {"D": float(ks.statistic), "p": float(ks.pvalue), "ours_mean": float(fo[k].mean())}
            row[k]["sg_mean"] = float(fs[k].mean())
        report["layouts"][tid] = row
        cells = " | ".join(
            f"D={v['D']:.3f} p={v['p']:.2f} (mean {v['ours_mean']:.2f} / {v['sg_mean']:.2f})" for v in row.values()
        )
        print(f"| {tid} | {cells} |")

    stats_ids = [t for t in args.stats_tasks.split(",") if t]
    print(f"(took {time.perf_counter() - t_sec:.0f} s)")
    t_sec = time.perf_counter()
    print(f"\n## 5. Random policy, paired: {args.episodes} SG episodes per task replayed in ours (mean +- s.e.)")
    sg_stats = run_sg_side(py, "stats", stats_ids, episodes=args.episodes, seed=args.seed)["tasks"]
    print("| task | return SG | return ours | cost SG | cost ours | goals SG | goals ours | mean abs cost diff|")
    print("|---|---|---|---|---|---|---|---|")
    report["paired"] = {}
    for tid in stats_ids:
        sg_eps = sg_stats[tid]["episodes"]
        ours = [paired_episode(tid, e, args.seed + i, sg_stats[tid]["max_episode_steps"]) for i, e in enumerate(sg_eps)]
        report["paired"][tid] = {
            "sg": [{k: v for k, v in e.items() if k != "start"} for e in sg_eps],
            "ours": ours,
        }
        col = lambda eps, k: [e[k] for e in eps]  # noqa: E731
        dcost = np.mean(np.abs(np.array(col(ours, "cost")) - np.array(col(sg_eps, "cost"))))
        print(
            f"| {tid} | {_fmt_mean(col(sg_eps, 'return'))} | {_fmt_mean(col(ours, 'return'))} "
            f"| {_fmt_mean(col(sg_eps, 'cost'))} | {_fmt_mean(col(ours, 'cost'))} "
            f"| {_fmt_mean(col(sg_eps, 'goals'))} | {_fmt_mean(col(ours, 'goals'))} | {dcost:.1f} |"
        )
    print(f"(took {time.perf_counter() - t_sec:.0f} s)")
    print(f"\n(all took {time.perf_counter() - t0:.0f} s)")
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
