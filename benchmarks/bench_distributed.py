"""Whole-loop speed of PPO-Lagrangian on 1 process against 2 torch.distributed processes (gloo), same machine;
the cost of one collective; the ceiling it implies for more ranks.

    .venv/bin/python benchmarks/bench_distributed.py [--epochs 2] [--steps-per-epoch 20000] [--update-iters 40]
        [--repeats 1] [--settings one,learner,allreduce,growing] [--collective-only]

Settings (``bench_ppo_lag.py``'s: 40000 steps as 2 epochs of 20000, 40 passes with KL early stop, 1 torch
thread per process), each at the same total of steps per epoch, all but ``learner4`` sampling 2 envs at a time:
- ``one``: 1 process x 2 envs, minibatch 64 (the usual run);
- ``learner``: ``--nproc 2 --num-envs 1 --dist-update learner``: the ranks sample in parallel, rank 0 updates
  on every rank's samples (global minibatch 64, the single process's update) and sends the parameters back;
- ``learner4``: the same with the default ``--num-envs 2`` per rank (4 envs, half the vector steps per rank);
- ``allreduce``: ``--nproc 2 --num-envs 1 --dist-update allreduce --minibatch-size 32``: every rank updates on
  its half, one gradient all-reduce per minibatch (global minibatch 64: the same number of Adam steps);
- ``growing``: ``--dist-update allreduce --minibatch-size 64``: the global minibatch grows with the ranks
  (128 here, half the Adam steps per pass: another algorithm, shown because it is what scales);
- ``independent``: two separate 1-process runs of half the steps each at the same time, no communication (what
  this machine allows right now; not in the default list).
steps/s is a run's steps over its training loop's wall time (progress.csv ``wall_time`` of the last epoch:
start-up, imports and env creation left out); the best of ``--repeats`` runs is shown. The KL early stop
ends updates after different numbers of passes on different samples, so the table also gives steps/s with
the update scaled to the 1-process run's passes ("at equal passes").

The collective: two ranks (plain processes with torchrun's variables) time ``all_reduce`` of the flat gradient
buffer of the Hopper actor + 2 critics (64x64 trunk, float32), the flat engine's exchange as it is called
(``distributed.weighted_mean``: the buffer and the sample weight in float64, one all-reduce) and, to fit the
ring model, an all-reduce of 1 to 2^18 float64 entries (median microseconds of 2000 calls). The ceiling table
then predicts steps/s against ranks from the measured 1-process rollout and update times (see docs/speed.md,
"Ranks").
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
Run = tuple[subprocess.Popen, Path]
SETTINGS = ("one", "learner", "learner4", "allreduce", "growing", "independent")
SIZES = (1, 256, 4096, 16384, 65536, 262144)  # float64 entries of the ring-model sweep


def start(nproc: int, num_envs: int, steps_per_epoch: int, minibatch: int, args: argparse.Namespace,
          mode: str = "learner") -> Run:
    """Start one ``cmdp train`` run (PPO-L) as a separate process; returns it and its run directory."""
    out = Path(tempfile.mkdtemp(prefix="cmdp-bench-dist-"))
    command = [sys.executable, "-m", "cmdp", "train", "--algo", "ppo_lag", "--task", args.task,
               "--total-steps", str(args.epochs * steps_per_epoch), "--steps-per-epoch", str(steps_per_epoch),
               "--num-envs", str(num_envs), "--update-iters", str(args.update_iters),
               "--minibatch-size", str(minibatch), "--out", str(out), "--no-tensorboard", "--no-progress-bar",
               "--nproc", str(nproc), "--dist-update", mode]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL), out


def finish(proc: subprocess.Popen, out: Path) -> dict[str, float]:
    """Wait for a run; its steps per second of training loop and its mean per-epoch times."""
    if proc.wait() != 0:
        raise RuntimeError(f"benchmark run in {out} failed with exit code {proc.returncode}")
    with (out / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    return {"steps_per_s": float(last["total_steps"]) / float(last["wall_time"]),
            "rollout_s": statistics.mean(float(r["time_rollout"]) for r in rows),
            "update_s": statistics.mean(float(r["time_update"]) for r in rows),
            "passes": statistics.mean(float(r["update_passes"]) for r in rows)}


def measure(setting: str, args: argparse.Namespace) -> dict[str, float]:
    """Steps/s and per-epoch times of one setting (see the module docstring)."""
    steps = args.steps_per_epoch
    if setting == "one":
        return finish(*start(1, 2, steps, 64, args))
    if setting == "learner":
        return finish(*start(2, 1, steps, 64, args, "learner"))
    if setting == "learner4":
        return finish(*start(2, 2, steps, 64, args, "learner"))
    if setting == "allreduce":
        return finish(*start(2, 1, steps, 32, args, "allreduce"))
    if setting == "growing":
        return finish(*start(2, 1, steps, 64, args, "allreduce"))
    pair = [start(1, 1, steps // 2, 32, args) for _ in range(2)]  # "independent": both at once
    results = [finish(*run) for run in pair]
    return {"steps_per_s": sum(r["steps_per_s"] for r in results), "rollout_s": float("nan"),
            "update_s": float("nan"), "passes": float("nan")}


# ----- the collective ---------------------------------------------------------------------------------------

def _median_us(fn: Any, calls: int) -> float:
    import torch.distributed as dist

    for _ in range(50):
        fn()
    dist.barrier()
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


def collective_worker(out: Path, calls: int) -> None:
    """One rank of the collective timing (RANK etc. set by ``collective_cost``); rank 0 writes ``out``."""
    import gymnasium as gym
    import numpy as np
    import torch
    import torch.distributed as dist

    from cmdp import distributed
    from cmdp.policies import make_actor_critic
    from cmdp.policies.flatstack import FlatStack

    torch.set_num_threads(1)
    distributed.init_from_env(60.0)
    agent = make_actor_critic(gym.spaces.Box(-1, 1, (11,), np.float32), gym.spaces.Box(-1, 1, (3,), np.float32))
    extras = [p for name, p in agent.actor.named_parameters() if not name.startswith("net.")]
    stack = FlatStack([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net], extras)
    grad = torch.randn_like(stack.grad)
    result: dict[str, Any] = {"entries": grad.numel()}
    buf32 = grad.clone()
    result["all_reduce_f32_us"] = _median_us(lambda: dist.all_reduce(buf32), calls)
    result["engine_exchange_us"] = _median_us(lambda: grad.copy_(distributed.weighted_mean(grad, 32.0)), calls)
    sweep = {}
    for n in SIZES:
        buf = torch.zeros(n, dtype=torch.float64)
        sweep[n] = _median_us(lambda buf=buf: dist.all_reduce(buf), max(200, calls // (1 + n // 16384)))
    result["sweep_us"] = sweep
    if distributed.is_main():
        out.write_text(json.dumps(result))
    distributed.shutdown()


def collective_cost(calls: int = 2000) -> dict[str, Any]:
    """Run ``collective_worker`` on 2 ranks of this machine; rank 0's timings."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = Path(tempfile.mkdtemp(prefix="cmdp-bench-coll-")) / "result.json"
    base = {**os.environ, "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "WORLD_SIZE": "2",
            "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, __file__, "--collective-worker", str(out), "--calls", str(calls)],
                              cwd=ROOT, env={**base, "RANK": str(r), "LOCAL_RANK": str(r)}) for r in range(2)]
    if any(p.wait() != 0 for p in procs):
        raise RuntimeError("the collective timing failed")
    return json.loads(out.read_text())


def ring_model(sweep: dict[str, float]) -> tuple[float, float]:
    """(alpha us per hop, beta us per byte) of a ring all-reduce fitted to the 2-rank sweep: with p ranks a
    ring all-reduce of n bytes takes 2 (p - 1) hops of n / p bytes, i.e. 2 alpha + n beta at p = 2."""
    points = sorted((int(n) * 8, us) for n, us in sweep.items())
    alpha = points[0][1] / 2
    (n0, t0), (n1, t1) = points[0], points[-1]
    return alpha, max(0.0, (t1 - t0) / (n1 - n0))


def ring_us(p: int, nbytes: int, alpha: float, beta: float) -> float:
    return 2 * (p - 1) * alpha + 2 * (p - 1) / p * nbytes * beta


def ceiling(one: dict[str, float], coll: dict[str, Any], args: argparse.Namespace,
            allreduce_run: dict[str, float] | None) -> list[str]:
    """Predicted steps/s against ranks (2, 8, 32) of the three ways, from the 1-process times and the
    collective: its 2-rank cost scaled by the ring model, once as timed alone and once as it costs inside a
    training run (from the ``allreduce`` setting's update time, when it ran; it adds the ranks' waiting for
    each other). Assumes a core per rank and sampling that splits perfectly."""
    alpha, beta = ring_model(coll["sweep_us"])
    n = args.steps_per_epoch
    steps = one["passes"] * -(-n // 64)  # sequential Adam steps per epoch at global minibatch 64
    r1, u1 = one["rollout_s"], one["update_s"]
    u = u1 / steps  # seconds per minibatch step (a 32-row step costs about the same: overhead-bound)
    nbytes = coll["entries"] * 8  # the exchange is float64
    alone = coll["engine_exchange_us"] * 1e-6
    in_run = alone
    if allreduce_run is not None:
        steps2 = allreduce_run["passes"] * -(-(n // 2) // 32)
        in_run = max(alone, allreduce_run["update_s"] / steps2 - u)
    lines = [f"\nring model fitted to the sweep: alpha {alpha:.1f} us per hop, beta {beta * 1e3:.3f} us per kB; "
             f"1 process: rollout {r1:.2f} s, update {u1:.2f} s per epoch = {steps:.0f} steps x {u * 1e3:.3f} ms; "
             f"one exchange at 2 ranks: {alone * 1e6:.0f} us alone, {in_run * 1e6:.0f} us inside training",
             "", "| ranks | exchange, us (alone / in training) | allreduce, global mb 64 | learner | "
             "growing mb (64/rank) |", "|---|---:|---:|---:|---:|",
             f"| 1 | - | {n / (r1 + u1):,.0f} | {n / (r1 + u1):,.0f} | {n / (r1 + u1):,.0f} |"]
    for p in (2, 8, 32):
        grow = ring_us(p, nbytes, alpha, beta) / ring_us(2, nbytes, alpha, beta)
        cs = (alone * grow, in_run * grow)
        allreduce = " / ".join(f"{n / (r1 / p + steps * (u + c)):,.0f}" for c in cs)
        learner = n / (r1 / p + u1)  # the exchange of the batch and the parameters: once per epoch, ~ms
        growing = " / ".join(f"{n / (r1 / p + steps / p * (u + c)):,.0f}" for c in cs)
        lines.append(f"| {p} | {cs[0] * 1e6:.0f} / {cs[1] * 1e6:.0f} | {allreduce} | {learner:,.0f} | {growing} |")
    lines.append(f"| limit | | {n / (steps * u):,.0f} (update alone) | {n / u1:,.0f} (update alone) | "
                 "grows with p |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--task", default="SafetyHopperVelocity-v1")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--steps-per-epoch", type=int, default=20000)
    parser.add_argument("--update-iters", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=1, help="runs of each setting (the best is shown)")
    parser.add_argument("--settings", default="one,learner,learner4,allreduce,growing",
                        help=f"comma-separated, of {', '.join(SETTINGS)}")
    parser.add_argument("--calls", type=int, default=2000, help="collectives timed per size")
    parser.add_argument("--collective-only", action="store_true", help="time the collective only")
    parser.add_argument("--collective-worker", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.collective_worker:
        collective_worker(Path(args.collective_worker), args.calls)
        return
    settings = [s for s in args.settings.split(",") if s]
    bad = [s for s in settings if s not in SETTINGS]
    if bad:
        parser.error(f"bad value for --settings: {bad[0]!r}; valid: {', '.join(SETTINGS)}")

    coll = collective_cost(args.calls)
    print(f"one collective, 2 gloo ranks on this machine ({os.cpu_count()} cores), median of {args.calls} calls:")
    print(f"- all_reduce of the flat gradient buffer ({coll['entries']} float32): {coll['all_reduce_f32_us']:.0f} us")
    print(f"- the flat engine's exchange (distributed.weighted_mean, float64 + weight): "
          f"{coll['engine_exchange_us']:.0f} us")
    print("- all_reduce of n float64: " + ", ".join(f"{n}: {us:.0f} us" for n, us in coll["sweep_us"].items()))
    if args.collective_only:
        return

    best: dict[str, dict[str, float]] = {}
    for _ in range(args.repeats):  # settings interleaved, so a burst of load elsewhere hits all of them
        for setting in settings:
            result = measure(setting, args)
            if setting not in best or result["steps_per_s"] > best[setting]["steps_per_s"]:
                best[setting] = result
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nPPO-L, {args.task}, {args.epochs} epochs x {args.steps_per_epoch} steps, {args.update_iters} "
          f"update passes, 1 torch thread per process; {os.cpu_count()} cores, load average {load:.1f} at the "
          f"end; best of {args.repeats}\n")
    print("| setting | steps/s | rollout s/epoch | update s/epoch | passes | vs 1 process | at equal passes |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    names = {"one": "1 process x 2 envs, minibatch 64",
             "learner": "`--nproc 2 --dist-update learner --num-envs 1` (global minibatch 64)",
             "learner4": "`--nproc 2 --dist-update learner` (x 2 envs each, global minibatch 64)",
             "allreduce": "`--nproc 2 --dist-update allreduce --minibatch-size 32` (global 64)",
             "growing": "`--nproc 2 --dist-update allreduce --minibatch-size 64` (global 128: fewer steps)",
             "independent": "2 independent 1-process runs x 1 env, no communication (ceiling)"}
    ref = best.get("one", {}).get("steps_per_s", float("nan"))
    one = best.get("one")

    def equal_passes(r: dict[str, float]) -> float:  # update time scaled to the 1-process run's passes
        if one is None:
            return float("nan")
        ref_loop = one["rollout_s"] + one["update_s"]
        return ref_loop / (r["rollout_s"] + r["update_s"] * one["passes"] / r["passes"])

    for setting in settings:
        r = best[setting]
        print(f"| {names[setting]} | {r['steps_per_s']:.0f} | {r['rollout_s']:.2f} | {r['update_s']:.2f} | "
              f"{r['passes']:.0f} | {r['steps_per_s'] / ref:.2f} | {equal_passes(r):.2f} |")
    if "one" in best:
        print("\n".join(ceiling(best["one"], coll, args, best.get("allreduce"))))


if __name__ == "__main__":
    main()
