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
from tasks.navigation.env import SUBSTEPS  # noqa: E402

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
    if args.json:
        out = {"note": note, "ours": ours, "sg": sg, "reset_s": resets, "mujoco_s_per_step": physics}
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
