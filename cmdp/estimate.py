"""Predict a grid's wall time before running it: a short probe run per (algo, task, solver), its measured
time per environment step, and a simulation of the runner's process pool.

Each probe is the grid's own cell (its first seed, every setting as planned) shortened to ``probe_epochs``
epochs of ``probe_epoch_steps`` steps, run in a fresh spawned process like a grid cell (one at a time, so
each has a core). From its progress.csv, the epochs after the first (which pays one-off warm-up) give the
rollout and update seconds per step; the process's whole time minus its epochs' is its start-up. A cell then
needs ``start-up + remaining steps x seconds per step``, where the remaining steps leave out what its last
checkpoint already holds (a finished cell needs nothing), so the estimate of a grid run in parts is the time
still to go.

Why per step: the rollout is linear in the steps; a first-order update does (passes x steps / minibatch)
minibatch steps, a second-order one Fisher products and critic passes over every sample, both linear in the
epoch's steps. What the probe cannot see: first-order methods stop their passes early once the KL exceeds
its target, which happens more or less often later in training, and the load of other work on the machine.

The grid's wall time with W workers follows the runner: cells start in the grid's order, each on the first
worker that frees up (``pool_makespan``); each worker is assumed to have a core to itself.
"""

from __future__ import annotations

import dataclasses
import heapq
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from cmdp.benchmark import Cell, CellResult, cell_state, run_local
from cmdp.errors import BadInputError, RunError

PROBE_EPOCHS = 2
DEFAULT_PROBE_EPOCH_STEPS = 4000
WORKER_COUNTS = (1, 2, 4, 8, 16)


@dataclass(frozen=True)
class Probe:
    """What one probe measured: seconds per environment step in the rollout and in the update (epochs after
    the first), the process's start-up seconds, and the probe's size."""

    algo: str
    task: str
    solver: str
    rollout_s_per_step: float
    update_s_per_step: float
    startup_s: float
    epoch_steps: int
    epochs: int

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.algo, self.task, self.solver)

    @property
    def steps_per_s(self) -> float:
        return 1.0 / (self.rollout_s_per_step + self.update_s_per_step)


def cell_key(cell: Cell) -> tuple[str, str, str]:
    return (cell.algo, cell.task, cell.solver)


def probe_cells(cells: list[Cell], folder: Path, epoch_steps: int = DEFAULT_PROBE_EPOCH_STEPS,
                epochs: int = PROBE_EPOCHS) -> list[Cell]:
    """One shortened copy of the first cell of each (algo, task, solver), its run directory under ``folder``."""
    if epochs < 2:
        raise BadInputError(f"epochs={epochs!r}; valid: at least 2 (the first epoch only warms up)")
    chosen: dict[tuple[str, str, str], Cell] = {}
    for cell in cells:
        chosen.setdefault(cell_key(cell), cell)
    probes = []
    for cell in chosen.values():
        run_dir = folder / cell.name
        train = {**cell.train, "total_steps": epoch_steps * epochs, "steps_per_epoch": epoch_steps,
                 "out": str(run_dir), "checkpoint_every": epochs, "tensorboard": False, "progress_bar": False}
        probes.append(dataclasses.replace(cell, run_dir=str(run_dir), train=train))
    return probes


def read_probe(cell: Cell, process_s: float) -> Probe:
    """The Probe of a finished probe cell from its progress.csv and the whole process time."""
    import pandas as pd

    rows = pd.read_csv(Path(cell.run_dir) / "progress.csv")
    if len(rows) < 2:
        raise RunError(f"probe {cell.name} logged {len(rows)} epochs; it needs at least 2")
    epoch_steps = int(cell.train["steps_per_epoch"])
    later = rows.iloc[1:]
    startup = process_s - float((rows["time_rollout"] + rows["time_update"]).sum())
    return Probe(cell.algo, cell.task, cell.solver, float(later["time_rollout"].median()) / epoch_steps,
                 float(later["time_update"].median()) / epoch_steps, max(startup, 0.0), epoch_steps, len(rows))


def run_probes(cells: list[Cell], epoch_steps: int = DEFAULT_PROBE_EPOCH_STEPS,
               folder: Path | None = None, log=print) -> list[Probe]:
    """Run the probes of ``cells`` one at a time in spawned processes (as the grid's cells run) and measure
    them. Probe runs go to ``folder`` (default: a temporary folder, removed afterwards)."""
    with tempfile.TemporaryDirectory(prefix="cmdp-estimate-") as tmp:
        probes = probe_cells(cells, Path(folder) if folder else Path(tmp), epoch_steps)
        finished: dict[str, float] = {}
        failed: list[str] = []
        last = [time.perf_counter()]

        def report(cell: Cell, result: CellResult) -> None:
            now = time.perf_counter()
            finished[cell.name] = now - last[0]
            last[0] = now
            if result.status == "failed":
                failed.append(f"{cell.name}: {result.error}")
            log(f"probe {cell.name}: {result.status}, {finished[cell.name]:.1f} s")

        run_local(probes, 1, report)
        if failed:
            raise RunError("probe runs failed: " + "; ".join(failed))
        return [read_probe(c, finished[c.name]) for c in probes]


def remaining_steps(cell: Cell) -> int:
    """Environment steps the cell still has to run: 0 when finished, else its budget minus what its last
    checkpoint holds."""
    from cmdp.checkpoint import latest_checkpoint

    total = int(cell.train.get("total_steps") or 0)
    if cell_state(cell) == "done":
        return 0
    latest = latest_checkpoint(Path(cell.run_dir))
    done = latest[0] * int(cell.train.get("steps_per_epoch", 20_000)) if latest else 0
    return max(total - done, 0)


def cell_seconds(cell: Cell, probe: Probe, steps: int | None = None) -> float:
    """Predicted seconds for the cell: start-up plus its remaining steps at the probe's rate (0 if none)."""
    steps = remaining_steps(cell) if steps is None else steps
    if steps <= 0:
        return 0.0
    return probe.startup_s + steps * (probe.rollout_s_per_step + probe.update_s_per_step)


def pool_makespan(durations: list[float], workers: int) -> float:
    """Wall time of jobs started in the given order, each on the first of ``workers`` workers to free up."""
    if workers < 1:
        raise BadInputError(f"workers={workers!r}; valid: a positive integer")
    free = [0.0] * min(workers, max(len(durations), 1))
    heapq.heapify(free)
    end = 0.0
    for duration in durations:
        start = heapq.heappop(free)
        end = max(end, start + duration)
        heapq.heappush(free, start + duration)
    return end


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"


def estimate_text(cells: list[Cell], probes: list[Probe], workers: int) -> tuple[str, list[dict[str, object]]]:
    """The printed estimate and its rows (one per probe: the probe's figures, runs and predicted seconds)."""
    by_key = {p.key: p for p in probes}
    steps = [remaining_steps(c) for c in cells]
    seconds = [cell_seconds(c, by_key[cell_key(c)], s) for c, s in zip(cells, steps, strict=True)]
    width = max((len(f"{p.algo} {p.task} {p.solver}") for p in probes), default=10)
    lines = [f"{'algo task solver':<{width}}  steps/s  rollout  start-up  runs to go  time to go (1 worker)"]
    rows: list[dict[str, object]] = []
    for probe in probes:
        mine = [i for i, c in enumerate(cells) if cell_key(c) == probe.key]
        steps_per_s, rollout_share = round(probe.steps_per_s, 1), round(probe.rollout_s_per_step * probe.steps_per_s, 3)
        startup_s, runs_to_go = round(probe.startup_s, 1), sum(steps[i] > 0 for i in mine)
        seconds_to_go = round(sum(seconds[i] for i in mine), 1)
        rows.append({"algo": probe.algo, "task": probe.task, "solver": probe.solver, "steps_per_s": steps_per_s,
                     "rollout_share": rollout_share, "startup_s": startup_s, "runs": len(mine),
                     "runs_to_go": runs_to_go, "steps_to_go": sum(steps[i] for i in mine),
                     "seconds_to_go": seconds_to_go})
        label = f"{probe.algo} {probe.task} {probe.solver}"
        lines.append(f"{label:<{width}}  {steps_per_s:7.0f}  {rollout_share:7.0%}  "
                     f"{startup_s:6.1f} s  {runs_to_go:4d}/{len(mine):<4d}  {_hours(seconds_to_go)}")
    total = sum(seconds)
    lines += ["", f"cells: {len(cells)}, to go: {sum(s > 0 for s in steps)} ({sum(steps)} steps); "
              f"CPU time to go: {_hours(total)}"]
    for count in sorted({*WORKER_COUNTS, workers}):
        mark = "  <- --workers" if count == workers else ""
        lines.append(f"wall time with {count:2d} worker{'s' if count > 1 else ' '}: "
                     f"{_hours(pool_makespan(seconds, count))}{mark}")
    lines.append(f"per task (a part to run with --tasks T), with {workers} worker{'s' if workers > 1 else ''}:")
    for task in dict.fromkeys(c.task for c in cells):
        task_seconds = [sec for c, sec in zip(cells, seconds, strict=True) if c.task == task]
        lines.append(f"  {task}: CPU {_hours(sum(task_seconds))}, wall {_hours(pool_makespan(task_seconds, workers))}")
    lines.append("(each worker on a core of its own; other load on the machine slows every run)")
    return "\n".join(lines), rows


def machine_line() -> str:
    """Date, CPU count and load average, to print beside an estimate."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average "
            f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
