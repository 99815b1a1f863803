"""Time per call of the safety layer's action projection, analytic (batched active set) against OSQP, Clarabel
and cvxpy, for E envs and m constraints.

For each E in --envs and m in --rows it builds E random feasible instances in k = --dim action dimensions,
as a safety layer meets them (mu ~ N(0, 4 I), G ~ N(0, I), h = G x0 + U(0, 1) with x0 ~ N(0, I), so the set
holds x0; most envs end with one to three active rows), and times
``solve_action_projection(problem, backend=...)`` (the median over repeats: at least --min-reps, until
--budget seconds are spent). Ratios are against the analytic backend (> 1: slower
than analytic). OSQP, Clarabel and cvxpy solve env by env; cvxpy only up to --cvxpy-max-envs envs (it takes
~10 ms per env). Every answer is checked against the analytic one: the largest |x - x_analytic| over the envs
the backend reports solved, and how many it does not (OSQP stops at its iteration limit on a few).

    .venv/bin/python benchmarks/bench_projection.py [--envs 1,2,8,64,256,1024] [--rows 1,2,4,6,8]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded BLAS, as in a training worker

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cmdp.solvers import ActionProjectionProblem, solve_action_projection  # noqa: E402

BACKENDS = ("analytic", "osqp", "clarabel", "cvxpy")


def instance(E: int, m: int, k: int, seed: int) -> ActionProjectionProblem:
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(E, m, k))
    h = np.einsum("emk,ek->em", G, rng.normal(size=(E, k))) + rng.uniform(0.0, 1.0, size=(E, m))
    return ActionProjectionProblem(2 * rng.normal(size=(E, k)), G, h)


def timed(problem: ActionProjectionProblem, backend: str, budget: float, min_reps: int) -> tuple[float, object]:
    times, answer = [], None
    start = time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < budget:
        t0 = time.perf_counter()
        answer = solve_action_projection(problem, backend=backend)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), answer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="1,2,8,64,256,1024")
    parser.add_argument("--rows", default="1,2,4,6,8")
    parser.add_argument("--dim", type=int, default=3, help="action dimension k (default 3, as SafetyBall3D)")
    parser.add_argument("--budget", type=float, default=0.3, help="seconds per cell and backend (default 0.3)")
    parser.add_argument("--min-reps", type=int, default=3)
    parser.add_argument("--cvxpy-max-envs", type=int, default=8)
    args = parser.parse_args()
    envs = [int(v) for v in args.envs.split(",")]
    rows = [int(v) for v in args.rows.split(",")]
    print(f"action projection, k = {args.dim}: median ms per call (ratio to analytic)")
    header = (f"{'E':>5} {'m':>2} " + " ".join(f"{b:>20}" for b in BACKENDS)
              + f" {'max |x - x_analytic|':>21} {'not solved':>10}")
    print(header)
    for E in envs:
        for m in rows:
            problem = instance(E, m, args.dim, seed=1000 * E + m)
            base, ref = timed(problem, "analytic", args.budget, args.min_reps)
            cells, worst, unsolved = [f"{1e3 * base:12.3f}        "], 0.0, int((~ref.ok).sum())
            for backend in BACKENDS[1:]:
                if backend == "cvxpy" and E > args.cvxpy_max_envs:
                    cells.append(f"{'-':>20}")
                    continue
                seconds, answer = timed(problem, backend, args.budget, 1 if E >= 256 else args.min_reps)
                ok = answer.ok & ref.ok
                worst = max(worst, float(np.abs(answer.x[ok] - ref.x[ok]).max(initial=0.0)))
                unsolved += int((~answer.ok).sum())
                cells.append(f"{1e3 * seconds:12.3f} ({seconds / base:5.1f}x)")
            print(f"{E:>5} {m:>2} " + " ".join(cells) + f" {worst:21.2e} {unsolved:>10}", flush=True)


if __name__ == "__main__":
    main()
