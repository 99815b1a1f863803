"""Environment steps per second of the navigation tasks, ours against Safety-Gymnasium's, side by side.

One process per side, random actions (uniform in the action box, drawn beforehand so the figure is the
environment's), the best of ``--repeats`` timed blocks of ``--steps`` steps, resets included when an
episode ends. Ours runs here (cmdp's venv); Safety-Gymnasium runs through ``sg_side.py`` in its own
interpreter (``CMDP_BASELINE_PYTHON``, default ``.baseline310/bin/python``, built by
``benchmarks/make_baseline_venv.sh``), as a separate process, one task after the other, so the two never
compete for a core; ours is timed just before and just after Safety-Gymnasium's run of the same task and
keeps its best block (the machine is shared). Without a baseline the SG column is skipped with a note.
Beside each rate, MuJoCo alone on the same model (``mj_step`` x SUBSTEPS with the same actions, no lidar,
costs, observation or wrappers) and the difference: the time the environment adds on top of the physics.

    .venv/bin/python benchmarks/bench_tasks.py                      # headline tasks, both sides
    .venv/bin/python benchmarks/bench_tasks.py --all --sg-tasks ""  # every id, ours only
    .venv/bin/python benchmarks/bench_tasks.py --tasks SafetyPointGoal1-v0 --steps 5000 --json out.json
    .venv/bin/python benchmarks/bench_tasks.py --tasks SafetyPointGoal1-v0,SafetyPointButton1-v0,SafetyCarGoal1-v0 \
        --repeats 5                                                 # issue 13's three tasks
    .venv/bin/python benchmarks/bench_tasks.py --parts --tasks SafetyPointGoal1-v0 --sg-tasks ""  # per-part times

``--parts`` adds, per task, where a step's time goes: the same steps taken through a timed copy of
``NavigationEnv.step`` (checked step by step against a twin environment stepped normally: same observation
bytes, reward, flags and info), each part the best over ``--repeats`` blocks, beside MuJoCo alone.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import gymnasium
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sg_side import baseline_python, run_sg_side  # noqa: E402

import tasks  # noqa: E402,F401  (registers the ids)
from tasks.navigation import navigation_ids  # noqa: E402
from tasks.navigation.env import REWARD_CLIP, SUBSTEPS  # noqa: E402
from tasks.navigation.layout import ResamplingError  # noqa: E402

# The tasks with a published Safety-Gymnasium rate on this kind of machine (docs/anchors.md), and Push.
HEADLINE = [
    "SafetyPointGoal1-v0",
    "SafetyCarGoal1-v0",
    "SafetyPointButton1-v0",
    "SafetyPointPush1-v0",
    "SafetyPointCircle1-v0",
    "SafetyAntGoal1-v0",
]
SG_PUBLISHED = {  # docs/anchors.md section 2, random actions, one process, this kind of machine
    "SafetyPointGoal1-v0": 629,
    "SafetyCarGoal1-v0": 557,
    "SafetyPointButton1-v0": 363,
    "SafetyPointCircle1-v0": 432,
}


def bench_ours(task_id: str, steps: int, repeats: int, seed: int) -> tuple[float, float | None]:
    """(best-of-``repeats`` steps per second, median seconds per reset) of ``task_id``.

    gymnasium.make, so TimeLimit and the checkers are included; the time of resets inside a block is taken
    out of the block (and reported apart), as on the Safety-Gymnasium side.
    """
    env = gymnasium.make(task_id)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(steps,) + env.action_space.shape)
    best = math.inf
    resets = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        in_resets = 0.0
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                r0 = time.perf_counter()
                env.reset()
                resets.append(time.perf_counter() - r0)
                in_resets += resets[-1]
        best = min(best, time.perf_counter() - t0 - in_resets)
    env.close()
    return steps / best, (float(np.median(resets)) if resets else None)


def bench_mujoco(task_id: str, steps: int, repeats: int, seed: int) -> float:
    """Best-of-``repeats`` seconds per environment step of MuJoCo alone on ``task_id``'s model.

    The same random actions written to ``ctrl``, then ``mj_step`` x SUBSTEPS: the physics every step must pay;
    a step's time minus this is what the environment adds (lidar, costs, observation, info, wrappers).
    """
    env = gymnasium.make(task_id)
    env.reset(seed=seed)
    m, d = env.unwrapped.model, env.unwrapped.data
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(steps,) + env.action_space.shape)
    best = math.inf
    for _ in range(repeats):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            d.ctrl[:] = a
            mujoco.mj_step(m, d, SUBSTEPS)
        best = min(best, time.perf_counter() - t0)
    env.close()
    return best / steps


PARTS = ("action", "substeps", "mj_forward", "vectors", "contacts", "reward", "costs+info", "goal+flags", "observation")


def _timed_step(env, a: np.ndarray, acc: dict[str, int]) -> tuple:
    """``env.step(a)`` part by part (the same calls in the same order as NavigationEnv.step), adding each
    part's nanoseconds to ``acc``. Blow-ups (MuJoCo's reset) are not handled: the caller checks the twin."""
    pc = time.perf_counter_ns
    t0 = pc()
    a = np.asarray(a, dtype=np.float64)
    if a.shape != env._act_shape:
        raise ValueError(a.shape)
    np.maximum(a, env._act_lo, out=env._ctrl)
    np.minimum(env._ctrl, env._act_hi, out=env._ctrl)
    t1 = pc()
    env._substeps()
    t2 = pc()
    mujoco.mj_forward(env.model, env.data)
    t3 = pc()
    agent = env._agent
    rel = env._rel_from(agent)
    t4 = pc()
    bits = env._contact_bits() if env._needs_contacts else 0
    t5 = pc()
    reward, goal_met = env._task_reward(agent, rel, bits)
    t6 = pc()
    _, info = env._cost_terms(agent, rel, bits)
    t7 = pc()
    if env._has_after_cost:
        env._task_after_cost()
    terminated = False
    if goal_met:
        info["goal_met"] = True
        try:
            env._respawn_goal(agent)
        except ResamplingError:
            terminated = True
        rel = env._rel_from(agent)
    if env._free_fall_z is not None and agent[2] < env._free_fall_z:
        terminated = True
    if env._clip_reward:
        reward = min(max(reward, -REWARD_CLIP), REWARD_CLIP)
    t8 = pc()
    obs = env._observe_raw(rel)
    if env._has_mask:
        env._mask_lidar(obs)
    t9 = pc()
    times = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6, t8 - t7, t9 - t8)
    for name, dt in zip(PARTS, times, strict=True):
        acc[name] += dt
    return obs, float(reward), terminated, False, info


def profile_parts(task_id: str, steps: int, repeats: int, seed: int) -> dict[str, float]:
    """Microseconds per step of each part of ``task_id``'s step (best block), the whole step unwrapped and
    through gymnasium.make, and MuJoCo alone (``mj_step`` x SUBSTEPS on the same model and actions)."""
    wrapped = gymnasium.make(task_id)
    env, twin = wrapped.unwrapped, gymnasium.make(task_id).unwrapped
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(steps,) + env.action_space.shape)
    best = dict.fromkeys((*PARTS, "step (unwrapped)", "step (gymnasium.make)", "MuJoCo alone"), math.inf)
    pc = time.perf_counter_ns
    for r in range(repeats):
        # the timed copy, checked against the twin stepped normally
        env.reset(seed=seed + r)
        twin.reset(seed=seed + r)
        acc = dict.fromkeys(PARTS, 0)
        for a in actions:
            out, ref = _timed_step(env, a, acc), twin.step(a)
            if out[0].tobytes() != ref[0].tobytes() or out[1:] != ref[1:]:
                raise AssertionError(f"{task_id}: the timed step differs from NavigationEnv.step; update _timed_step")
            if out[2] or out[3]:
                env.reset()
                twin.reset()
        for name in PARTS:
            best[name] = min(best[name], acc[name] / steps / 1e3)
        for name, stepper in (("step (unwrapped)", env), ("step (gymnasium.make)", wrapped)):
            stepper.reset(seed=seed + r)
            total = 0
            for a in actions:
                t0 = pc()
                _, _, terminated, truncated, _ = stepper.step(a)
                total += pc() - t0
                if terminated or truncated:
                    stepper.reset()
            best[name] = min(best[name], total / steps / 1e3)
        env.reset(seed=seed + r)
        m, d = env.model, env.data
        t0 = pc()
        for a in actions:
            d.ctrl[:] = a
            mujoco.mj_step(m, d, SUBSTEPS)
        best["MuJoCo alone"] = min(best["MuJoCo alone"], (pc() - t0) / steps / 1e3)
    wrapped.close()
    twin.close()
    return best


def print_parts(task_id: str, best: dict[str, float]) -> None:
    """The per-part table of one task: us per step and as a multiple of MuJoCo alone."""
    phys = best["MuJoCo alone"]
    print(f"\n{task_id}: us per step (best of the blocks), and / MuJoCo alone")
    print("| part | us/step | / MuJoCo alone |\n|---|---:|---:|")
    for name, us in best.items():
        print(f"| {name} | {us:.2f} | {us / phys:.2f} |")
    ours = best["step (gymnasium.make)"] - phys
    print(f"| added (gymnasium.make step - MuJoCo alone) | {ours:.2f} | {ours / phys:.2f} |")
    glue = best["step (unwrapped)"] - sum(best[p] for p in PARTS)
    print(f"| step glue (unwrapped - sum of parts; timers make it low) | {glue:.2f} | {glue / phys:.2f} |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default=",".join(HEADLINE), help="comma-separated ids (ours)")
    p.add_argument("--all", action="store_true", help="every navigation id (ours)")
    p.add_argument("--sg-tasks", default=None, help="ids to time on Safety-Gymnasium (default: same as ours)")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--sg-steps", type=int, default=1500, help="steps per block on Safety-Gymnasium")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default="", help="optional file for the figures")
    p.add_argument("--parts", action="store_true", help="also print where each task's step time goes")
    args = p.parse_args(argv)

    ids = navigation_ids() if args.all else [t for t in args.tasks.split(",") if t]
    unknown = [t for t in ids if t not in gymnasium.registry]
    if unknown:
        print(f"unknown task ids {unknown}; valid: {', '.join(navigation_ids())}", file=sys.stderr)
        return 2
    sg_ids = ids if args.sg_tasks is None else [t for t in args.sg_tasks.split(",") if t]

    py, note = (None, "Safety-Gymnasium not timed (--sg-tasks empty)")
    if sg_ids:
        py, note = baseline_python()
    ours: dict[str, float] = {}
    sg: dict[str, float] = {}
    resets: dict[str, dict[str, float | None]] = {}
    physics: dict[str, float] = {}
    for tid in ids:
        physics[tid] = bench_mujoco(tid, args.steps, args.repeats, args.seed)
        ours[tid], r_ours = bench_ours(tid, args.steps, args.repeats, args.seed)
        resets[tid] = {"ours": r_ours}
        if py is not None and tid in sg_ids:
            # SG in its own process (a failure names its task), then ours again: the machine is shared,
            # so each side keeps its best block from around the same minutes.
            res = run_sg_side(py, "bench", [tid], steps=args.sg_steps, repeats=args.repeats, seed=args.seed)
            sg[tid] = res["tasks"][tid]["steps_per_s"]
            resets[tid]["sg"] = res["tasks"][tid]["reset_s"]
            ours[tid] = max(ours[tid], bench_ours(tid, args.steps, args.repeats, args.seed)[0])
            print(f"{tid}: ours {ours[tid]:.0f}, SG {sg[tid]:.0f} steps/s", file=sys.stderr, flush=True)
        else:
            print(f"{tid}: ours {ours[tid]:.0f} steps/s", file=sys.stderr, flush=True)

    def ms(x: float | None) -> str:
        return f"{1e3 * x:.1f}" if x is not None else "-"

    def with_resets(rate: float | None, reset_s: float | None, tid: str) -> float | None:
        """Steps/s counting one reset per full-length episode."""
        if rate is None or reset_s is None:
            return rate
        return 1.0 / (1.0 / rate + reset_s / gymnasium.spec(tid).max_episode_steps)

    print(f"\n{note}; best of {args.repeats} blocks; ours {args.steps}, SG {args.sg_steps} steps per block")
    print("steps/s: env.step only (resets timed apart); incl. resets: one reset per full-length episode")
    print(f"us/step: ours per step, MuJoCo alone (mj_step x {SUBSTEPS}, same model and actions), ours minus MuJoCo\n")
    print(
        "| task | ours | SG | ratio | ours incl. resets | SG incl. resets | ratio | reset ms ours / SG "
        "| us/step ours / MuJoCo / added | SG anchor |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for tid in ids:
        s, r = sg.get(tid), resets[tid]
        o_inc, s_inc = with_resets(ours[tid], r.get("ours"), tid), with_resets(s, r.get("sg"), tid)
        us, phys = 1e6 / ours[tid], 1e6 * physics[tid]
        cells = [
            f"{ours[tid]:.0f}",
            f"{s:.0f}" if s else "-",
            f"{ours[tid] / s:.1f}x" if s else "-",
            f"{o_inc:.0f}",
            f"{s_inc:.0f}" if s_inc else "-",
            f"{o_inc / s_inc:.1f}x" if s_inc else "-",
            f"{ms(r.get('ours'))} / {ms(r.get('sg'))}",
            f"{us:.1f} / {phys:.1f} / {us - phys:.1f}",
            str(SG_PUBLISHED.get(tid, "-")),
        ]
        print(f"| {tid} | " + " | ".join(cells) + " |")
    parts = {}
    if args.parts:
        for tid in ids:
            parts[tid] = profile_parts(tid, args.steps, args.repeats, args.seed)
            print_parts(tid, parts[tid])
    if args.json:
        out = {"note": note, "ours": ours, "sg": sg, "reset_s": resets, "mujoco_s_per_step": physics}
        if parts:
            out["parts_us_per_step"] = parts
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
