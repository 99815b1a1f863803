"""Running many cells: a local pool of spawned processes (``run_local``) or Ray tasks (``run_ray``), both calling
the same worker function (``cmdp.benchmark.cells.execute``), and ``run_benchmark``, which skips finished
cells, runs the rest on one of them and writes the tables.

A fresh ``spawn`` process per run keeps a run's threads, seeds and memory from leaking into the next. A
finished cell is skipped on restart; an unfinished one resumes from its last checkpoint; a failed one is
reported and the rest of the grid goes on.
"""

from __future__ import annotations

import os
import sys
import traceback
import uuid
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from cmdp.benchmark.cells import CellResult, cell_state, execute, record_failure
from cmdp.benchmark.plan import Cell
from cmdp.benchmark.tables import write_results_table, write_summary
from cmdp.errors import BadInputError, choice_error
from cmdp.run_files import STARTED_FILE

BACKENDS = ("local", "ray")
MAX_ATTEMPTS = 2  # a cell whose worker process dies is tried this many times


RunFn = Callable[[Cell, str], CellResult]
Report = Callable[[Cell, CellResult], None]


def default_workers() -> int:
    """The CPUs this process may use (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _init_worker() -> None:
    # One run per core: keep BLAS/OpenMP from starting a thread per core in every worker.
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def _was_running(cell: Cell, token: str) -> bool:
    path = Path(cell.run_dir) / STARTED_FILE
    return path.exists() and path.read_text() == token


def _spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, a fresh process per run (3.11+; on 3.10 spawned workers are
    reused, which the runs tolerate)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    if sys.version_info >= (3, 11):
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                   max_tasks_per_child=1)
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)


def run_local(cells: list[Cell], workers: int, report: Report, run_fn: RunFn = execute) -> list[CellResult]:
    """Run ``cells`` in a pool of ``workers`` spawned processes, a fresh one per cell. If a worker process
    dies (a crash, not an exception) the pool breaks: the cells it was running are charged an attempt and
    everything unfinished goes to a fresh pool; a cell is failed after ``MAX_ATTEMPTS`` such deaths."""
    results: dict[str, CellResult] = {}
    attempts = {c.name: 0 for c in cells}
    pending = list(cells)
    while pending:
        token = uuid.uuid4().hex
        retry: list[Cell] = []
        with _spawn_pool(max(1, min(workers, len(pending)))) as pool:
            futures = {pool.submit(run_fn, cell, token): cell for cell in pending}
            remaining = set(futures)
            while remaining:
                finished, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for future in finished:
                    cell = futures[future]
                    try:
                        result = future.result()
                    except BrokenProcessPool as err:
                        if _was_running(cell, token):
                            attempts[cell.name] += 1
                        if attempts[cell.name] < MAX_ATTEMPTS:
                            retry.append(cell)
                            continue
                        result = CellResult(cell.name, "failed", 0.0, f"its worker process died ({err})")
                        record_failure(Path(cell.run_dir),
                                        f"its worker process died {MAX_ATTEMPTS} times: {err}\n")
                    except Exception as err:  # noqa: BLE001 (e.g. a result that cannot be unpickled)
                        result = CellResult(cell.name, "failed", 0.0, f"{type(err).__name__}: {err}")
                        record_failure(Path(cell.run_dir), traceback.format_exc())
                    results[cell.name] = result
                    report(cell, result)
        pending = retry
    return [results[c.name] for c in cells]


def run_ray(cells: list[Cell], workers: int | None, report: Report,
            run_fn: RunFn = execute) -> list[CellResult]:
    """Run ``cells`` as Ray tasks (one CPU each; at most ``workers`` in flight when given). Connects to the
    cluster in RAY_ADDRESS, else starts a local one. Every node must see ``--out`` (a shared filesystem)."""
    try:
        import ray
    except ImportError:
        raise BadInputError("backend 'ray' needs the ray package (pip install 'cmdp[ray]'); valid backends: "
                            + ", ".join(BACKENDS)) from None
    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS") or None)
    remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1)(run_fn)
    token = uuid.uuid4().hex
    queue = list(cells)
    in_flight: dict[object, Cell] = {}  # Ray's ObjectRef -> its cell
    results: dict[str, CellResult] = {}
    limit = workers or len(cells)
    while queue or in_flight:
        while queue and len(in_flight) < limit:
            cell = queue.pop(0)
            in_flight[remote.remote(cell, token)] = cell
        finished, _ = ray.wait(list(in_flight), num_returns=1)
        for ref in finished:
            cell = in_flight.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as err:  # noqa: BLE001 (a dead worker or node fails that cell only)
                result = CellResult(cell.name, "failed", 0.0, f"{type(err).__name__}: {err}")
                record_failure(Path(cell.run_dir), f"{type(err).__name__}: {err}\n")
            results[cell.name] = result
            report(cell, result)
    return [results[c.name] for c in cells]


@dataclass
class BenchmarkOutcome:
    results: list[CellResult]
    results_csv: Path
    summary_csv: Path

    @property
    def failed(self) -> list[CellResult]:
        return [r for r in self.results if r.status == "failed"]


def _print_report(total: int) -> Report:
    count = [0]

    def report(cell: Cell, result: CellResult) -> None:
        count[0] += 1
        extra = f": {result.error}" if result.error else ""
        print(f"[{count[0]}/{total}] {result.status:7s} {cell.name} ({result.wall_time:.1f} s){extra}",
              flush=True)

    return report


def run_benchmark(cells: list[Cell], out_dir: str | Path, workers: int | None = None, backend: str = "local",
                  run_fn: RunFn = execute, report: Report | None = None) -> BenchmarkOutcome:
    """Run every unfinished cell and write DIR/results.csv and DIR/summary.csv."""
    if backend not in BACKENDS:
        raise choice_error("backend", backend, BACKENDS)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = report or _print_report(len(cells))
    results: dict[str, CellResult] = {}
    todo = []
    for cell in cells:
        try:
            state = cell_state(cell)
        except Exception as err:  # noqa: BLE001 (a bad cell, e.g. an unknown task, fails alone)
            results[cell.name] = CellResult(cell.name, "failed", 0.0, f"{type(err).__name__}: {err}")
            record_failure(Path(cell.run_dir), f"{type(err).__name__}: {err}\n")
            report(cell, results[cell.name])
            continue
        if state == "done":
            results[cell.name] = CellResult(cell.name, "skipped")
            report(cell, results[cell.name])
        else:
            todo.append(cell)
    if todo:
        if backend == "ray":
            ran = run_ray(todo, workers, report, run_fn)
        else:
            ran = run_local(todo, workers or default_workers(), report, run_fn)
        results.update((r.name, r) for r in ran)
    ordered = [results[c.name] for c in cells]
    return BenchmarkOutcome(ordered, write_results_table(cells, out_dir),
                            write_summary(cells, ordered, out_dir))
