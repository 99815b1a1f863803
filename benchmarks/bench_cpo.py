"""Whole-loop speed of CPO: cmdp beside OmniSafe 0.5.0's CPO at its defaults, same task and budget, same machine.

    .venv/bin/python benchmarks/bench_cpo.py [--epochs 2] [--steps-per-epoch 20000] [--task SafetyHopperVelocity-v1]
        [--engines flat,autograd] [--no-baseline]

Budget and sampling as ``bench_ppo_lag.py``: 2 epochs of 20000 steps, 2 envs, one torch thread, seed 0. The
update is each library's CPO at its defaults, which agree: 15 conjugate-gradient iterations, damping 0.1,
target KL 0.01, line search of 15 trials x 0.8, critics 10 passes of minibatch 128 at lr 1e-3 (OmniSafe
also adds its critic L2 penalty of 1e-3 and clips critic gradients at 40; cmdp's defaults do not). Both
run in this invocation: OmniSafe as a separate process from the Python 3.10 venv named by
CMDP_BASELINE_PYTHON (default .baseline310/bin/python, built by benchmarks/make_baseline_venv.sh); without it
the baseline is skipped. Prints per-epoch rollout and update seconds, whole-loop steps/s (steps over rollout +
update), the process wall clock (start-up included) and the ratios. cmdp's update is split further into
critic fitting, surrogate build, conjugate gradient, solve and line search (its ``time_*`` columns).
``--engines`` times cmdp once per critic-fitting engine (flat, the default; autograd, the fitter before it).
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
from typing import Any

HERE = Path(__file__).resolve().parent
BASELINE = os.environ.get("CMDP_BASELINE_PYTHON", str(HERE.parent / ".baseline310" / "bin" / "python"))


def ours(task: str, epochs: int, steps_per_epoch: int, seed: int, engine: str = "flat") -> dict[str, Any]:
    """cmdp's CPO at its defaults (critics fitted by ``engine``): wall clock of ``train`` and the per-epoch
    columns of its progress.csv."""
    from cmdp.algorithms import algorithm_class
    from cmdp.config import TrainConfig
    from cmdp.trainer import train

    out = tempfile.mkdtemp(prefix="cmdp-bench-cpo-")
    cfg = TrainConfig(algo="cpo", task=task, seed=seed, total_steps=epochs * steps_per_epoch,
                      steps_per_epoch=steps_per_epoch, num_envs=2, out=out, tensorboard=False,
                      progress_bar=False)
    start = time.perf_counter()
    train(cfg, algorithm_class("cpo").Config(engine=engine))
    wall = time.perf_counter() - start
    with (Path(out) / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    epochs_out = []
    for r in rows:
        epoch = {"rollout_s": float(r["time_rollout"]), "update_s": float(r["time_update"]),
                 "ep_ret": float(r["ep_return"]), "ep_cost": float(r["ep_cost"])}
        epoch.update({k: float(v) for k, v in r.items()
                      if (k.startswith("time_") or k == "solve_time") and v not in ("", None)})
        epochs_out.append(epoch)
    return {"wall_s": wall, "epochs": epochs_out}


def baseline(task: str, epochs: int, steps_per_epoch: int, seed: int) -> dict[str, Any] | None:
    """OmniSafe 0.5.0's CPO (defaults; 2 envs, 1 thread) in the baseline venv; None when it cannot run."""
    if not Path(BASELINE).exists():
        print(f"(baseline skipped: no OmniSafe venv at {BASELINE}; set CMDP_BASELINE_PYTHON)")
        return None
    command = [BASELINE, str(HERE / "omnisafe_side.py"), "--algo", "CPO", "--task", task, "--epochs", str(epochs),
               "--steps-per-epoch", str(steps_per_epoch), "--update-iters", "10", "--minibatch", "128",
               "--envs", "2", "--seed", str(seed)]
    # the baseline's mujoco 2.3 segfaults with MUJOCO_GL=egl (which `import tasks` sets for rendering)
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        print(f"(baseline failed with exit code {proc.returncode}: {proc.stderr[-2000:]})")
        return None
    return json.loads(lines[-1])


def mean(values: list[float]) -> float:
    return sum(values) / len(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--task", default="SafetyHopperVelocity-v1")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--steps-per-epoch", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-baseline", action="store_true", help="time cmdp only (profiling)")
    parser.add_argument("--engines", default="flat", help="comma-separated critic-fitting engines to time "
                        "(flat, the default; autograd: the fitter before it)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    mine_all = {e: ours(args.task, args.epochs, args.steps_per_epoch, args.seed, e) for e in args.engines.split(",")}
    theirs = None if args.no_baseline else baseline(args.task, args.epochs, args.steps_per_epoch, args.seed)

    def summary(result: dict[str, Any]) -> tuple[float, float, float]:
        rollout = mean([e["rollout_s"] for e in result["epochs"]])
        update = mean([e["update_s"] for e in result["epochs"]])
        return rollout, update, args.steps_per_epoch / (rollout + update)

    print(f"\nCPO, {args.task}, {args.epochs} epochs of {args.steps_per_epoch} steps, 2 envs, 1 torch thread, "
          f"seed {args.seed}, each library's defaults\n")
    print("| | rollout s/epoch | update s/epoch | whole loop steps/s | wall s (incl. start-up) |")
    print("|---|---|---|---|---|")
    for engine, mine in mine_all.items():
        r, u, sps = summary(mine)
        print(f"| cmdp CPO, engine {engine} | {r:.2f} | {u:.2f} | {sps:,.0f} | {mine['wall_s']:.1f} |")
    if theirs:
        r2, u2, sps2 = summary(theirs)
        print(f"| OmniSafe 0.5.0 CPO | {r2:.2f} | {u2:.2f} | {sps2:,.0f} | {theirs['wall_s']:.1f} |")
    for engine, mine in mine_all.items():
        phases = sorted({k for e in mine["epochs"] for k in e if k.startswith("time_") or k == "solve_time"}
                        - {"time_rollout"})
        if phases:
            print(f"\ncmdp's epoch ({engine}), seconds: " + ", ".join(
                f"{k.replace('time_', '')} {mean([e.get(k, float('nan')) for e in mine['epochs']]):.3f}"
                for k in phases))
    if theirs:
        for engine, mine in mine_all.items():
            r, u, sps = summary(mine)
            print(f"\nratio cmdp ({engine}) / OmniSafe: whole loop {sps / sps2:.2f}x, update {u2 / u:.2f}x, "
                  f"rollout {r2 / r:.2f}x (wall clock incl. start-up: {theirs['wall_s'] / mine['wall_s']:.2f}x)")


if __name__ == "__main__":
    sys.exit(main())
