"""Whole-loop speed of PPO-Lagrangian: cmdp beside OmniSafe 0.5.0, same task and settings, same machine.

    .venv/bin/python benchmarks/bench_ppo_lag.py [--epochs 2] [--task SafetyHopperVelocity-v1]

Settings (both libraries): 20000 steps per epoch, 40 update passes with KL early stop, minibatch 64, 2 envs,
one torch thread. Prints env-alone steps/s (our vector env, random actions), our whole-loop steps/s and
OmniSafe's, the ratio, and our sampling rate inside training (an epoch's steps over its rollout time) as a
share of the env-alone rate. OmniSafe only imports on Python 3.10: it runs as a separate process from the venv
named by CMDP_BASELINE_PYTHON (default .baseline310/bin/python, built by
benchmarks/make_baseline_venv.sh); without it the baseline is skipped.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BASELINE = os.environ.get("CMDP_BASELINE_PYTHON", str(HERE.parent / ".baseline310" / "bin" / "python"))


def env_alone(task: str, steps: int, num_envs: int = 2) -> float:
    from cmdp.envs import make_vector_env

    envs = make_vector_env(task, num_envs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(256)]
    start = time.perf_counter()
    for t in range(steps // num_envs):
        envs.step(actions[t % 256])
    return steps / (time.perf_counter() - start)


def ours(task: str, epochs: int, steps_per_epoch: int, engine: str = "flat") -> dict:
    from cmdp.algorithms import algorithm_class
    from cmdp.config import TrainConfig
    from cmdp.trainer import train

    out = tempfile.mkdtemp(prefix="cmdp-bench-")
    cfg = TrainConfig(
        algo="ppo_lag",
        task=task,
        total_steps=epochs * steps_per_epoch,
        steps_per_epoch=steps_per_epoch,
        num_envs=2,
        out=out,
        tensorboard=False,
        progress_bar=False,
    )
    algo = algorithm_class("ppo_lag").Config(update_iters=40, minibatch_size=64, engine=engine)
    start = time.perf_counter()
    train(cfg, algo)
    wall = time.perf_counter() - start
    rows = list(csv.DictReader(open(Path(out) / "progress.csv")))
    return {
        "wall_s": wall,
        "steps": epochs * steps_per_epoch,
        "epochs": [
            {
                "rollout_s": float(r["time_rollout"]),
                "update_s": float(r["time_update"]),
                "passes": float(r["update_passes"]),
            }
            for r in rows
        ],
    }


def baseline(task: str, epochs: int, steps_per_epoch: int) -> dict | None:
    if not Path(BASELINE).exists():
        print(f"(baseline skipped: no OmniSafe venv at {BASELINE}; set CMDP_BASELINE_PYTHON)")
        return None
    proc = subprocess.run(
        [
            BASELINE,
            str(HERE / "omnisafe_side.py"),
            "--task",
            task,
            "--epochs",
            str(epochs),
            "--steps-per-epoch",
            str(steps_per_epoch),
        ],
        capture_output=True,
        text=True,
        # `import tasks` set MUJOCO_GL=egl for headless rendering; the baseline's mujoco 2.3 segfaults with it
        env={k: v for k, v in os.environ.items() if k != "MUJOCO_GL"},
    )
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        print(f"(baseline failed with exit code {proc.returncode}: {proc.stderr[-2000:]})")
        return None
    return json.loads(lines[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="SafetyHopperVelocity-v1")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--steps-per-epoch", type=int, default=20000)
    parser.add_argument("--engines", default="flat", help="comma-separated first-order engines to time "
                        "(flat, autograd: the engine before issue 13)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    alone = env_alone(args.task, args.steps_per_epoch)
    mine_all = {e: ours(args.task, args.epochs, args.steps_per_epoch, e) for e in args.engines.split(",")}
    mine = next(iter(mine_all.values()))
    theirs = baseline(args.task, args.epochs, args.steps_per_epoch)

    def summary(result: dict) -> tuple[float, float, float]:
        epochs = result["epochs"]
        rollout = float(np.mean([e["rollout_s"] for e in epochs]))
        update = float(np.mean([e["update_s"] for e in epochs]))
        return rollout, update, args.steps_per_epoch / (rollout + update)

    print(
        f"\n{args.task}, {args.epochs} epochs of {args.steps_per_epoch} steps, 40 passes, minibatch 64, 2 envs\n"
    )
    print("| | rollout s/epoch | update s/epoch | whole loop steps/s | wall s (incl. start-up) |")
    print("|---|---|---|---|---|")
    print(f"| env alone (vector env, random actions) | | | {alone:,.0f} | |")
    for engine, result in mine_all.items():
        r, u, s_ = summary(result)
        passes = np.mean([e["passes"] for e in result["epochs"]])
        print(f"| cmdp PPO-L, engine {engine} (mean {passes:.0f} passes) | {r:.1f} | {u:.1f} | {s_:,.0f} | "
              f"{result['wall_s']:.0f} |")
    r, u, sps = summary(mine)
    print(f"\nsampling inside training: {args.steps_per_epoch / r:,.0f} steps/s, "
          f"{args.steps_per_epoch / r / alone:.0%} of the env-alone rate (benchmarks/bench_sampling.py times it apart)")
    if theirs:
        r2, u2, sps2 = summary(theirs)
        print(f"| OmniSafe 0.5.0 PPOLag | {r2:.1f} | {u2:.1f} | {sps2:,.0f} | {theirs['wall_s']:.0f} |")
        for engine, result in mine_all.items():
            print(
                f"\nratio cmdp ({engine}) / OmniSafe, whole loop steps/s: {summary(result)[2] / sps2:.2f}x "
                f"(wall clock incl. start-up: {theirs['wall_s'] / result['wall_s']:.2f}x)"
            )


if __name__ == "__main__":
    sys.exit(main())
