"""Reading benchmark results: one run directory, a grid directory, or a grid's ``results.csv``.

The tidy table has one row per (run, epoch): the run's configuration columns (``CONFIG_COLUMNS``) followed by
every column of its ``progress.csv``. A run directory holds ``config.json`` (written by the trainer),
``progress.csv`` and, when the benchmark runner made it, ``cell.json`` (the grid cell: algo, task, solver,
seed) and a status marker (``DONE.json`` when finished, ``error.txt`` when it failed).

This module reads files only: it never trains, and from ``cmdp`` it imports only the file names
(:mod:`cmdp.run_files`) and the errors (:mod:`cmdp.errors`), neither of which needs torch.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from cmdp.errors import ResultsError
from cmdp.run_files import (
    CELL_FILE,
    DONE_MARKER,
    ERROR_FILE,
    PROGRESS_FILE,
    RESULTS_FILE,
    RUN_CONFIG_FILE,
    RUNS_FOLDER,
)

# The solver of a run whose algorithm solves no subproblem (the solver axis does not apply to it).
NO_SOLVER = "none"

CONFIG_COLUMNS = ("run", "algo", "task", "solver", "seed", "cost_limit", "cost_form", "steps_per_epoch",
                  "num_envs", "planned_steps", "status")

# Metric columns every progress.csv has (the trainer's contract); the analysis needs at least these.
CORE_METRICS = ("epoch", "total_steps", "ep_return", "ep_cost", "ep_length")


def run_status(run_dir: Path) -> str:
    """``done`` (finished marker), ``failed`` (error file) or ``incomplete`` (neither: running or killed)."""
    if (run_dir / DONE_MARKER).exists():
        return "done"
    if (run_dir / ERROR_FILE).exists():
        return "failed"
    return "incomplete"


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def run_metadata(run_dir: Path) -> dict[str, object]:
    """The configuration columns of one run, from its ``cell.json`` (grid runs) and ``config.json``."""
    config, cell = _read_json(run_dir / RUN_CONFIG_FILE), _read_json(run_dir / CELL_FILE)
    return {
        "run": run_dir.name,
        "algo": cell.get("algo", config.get("algo", "")),
        "task": cell.get("task", config.get("task", "")),
        # Without a cell file nobody said whether the solver mattered, so report the configured one.
        "solver": cell.get("solver", config.get("solver", NO_SOLVER)),
        "seed": cell.get("seed", config.get("seed", -1)),
        "cost_limit": _total_limit(config),
        "cost_form": config.get("cost_form", ""),
        "steps_per_epoch": config.get("steps_per_epoch", -1),
        "num_envs": config.get("num_envs", -1),
        "planned_steps": config.get("total_steps", -1),
        "status": run_status(run_dir),
        **per_key_limits(config),
    }


def cost_keys(config: dict) -> list[str]:
    """The run's constraint cost keys (``--cost-keys``; ``["cost"]`` for runs from before it existed)."""
    return [k.strip() for k in str(config.get("cost_keys", "cost")).split(",")]


def _limits(config: dict) -> list[float]:
    limit = config.get("cost_limit", float("nan"))
    limits = [float(v) for v in limit] if isinstance(limit, list | tuple) else [float(limit)]
    return limits * len(cost_keys(config)) if len(limits) == 1 else limits


def _total_limit(config: dict) -> float:
    """The run's cost limit; with several cost keys the sum of their limits (``ep_cost`` is the summed cost)."""
    return float(sum(_limits(config)))


def per_key_limits(config: dict) -> dict[str, float]:
    """``cost_limit_<key>`` per constraint of a run with cost keys other than the default ``cost``."""
    keys = cost_keys(config)
    if keys == ["cost"]:
        return {}
    return {f"cost_limit_{k}": d for k, d in zip(keys, _limits(config), strict=True)}


def load_run(run_dir: str | Path) -> pd.DataFrame:
    """One run's progress as tidy rows (configuration columns first). An empty or missing progress.csv
    gives an empty frame with the configuration columns."""
    run_dir = Path(run_dir)
    meta = run_metadata(run_dir)
    progress = run_dir / PROGRESS_FILE
    try:
        frame = pd.read_csv(progress) if progress.exists() else pd.DataFrame()
    except pd.errors.EmptyDataError:
        frame = pd.DataFrame()
    # A metric that shares a name with a configuration column keeps its values under a prefixed name.
    frame = frame.rename(columns={c: f"metric_{c}" for c in frame.columns if c in CONFIG_COLUMNS})
    for i, key in enumerate(CONFIG_COLUMNS):
        frame.insert(i, key, [meta[key]] * len(frame))
    for key in meta:  # the per-key limits of a run with several constraints (cost_limit_<key>)
        if key not in CONFIG_COLUMNS and key not in frame:
            frame[key] = [meta[key]] * len(frame)
    return frame


def run_directories(grid_dir: str | Path) -> list[Path]:
    """Run folders of a grid (``GRID/runs/*`` holding a config or progress file), sorted by name."""
    folder = Path(grid_dir) / RUNS_FOLDER
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir()
                  if p.is_dir() and ((p / PROGRESS_FILE).exists() or (p / RUN_CONFIG_FILE).exists()))


def collect_runs(grid_dir: str | Path) -> pd.DataFrame:
    """The tidy table of every run in a grid directory (runs without progress contribute no rows)."""
    frames = [load_run(d) for d in run_directories(grid_dir)]
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=list(CONFIG_COLUMNS) + list(CORE_METRICS))
    return pd.concat(frames, ignore_index=True, sort=False)


def load_results(path: str | Path) -> pd.DataFrame:
    """Read results from a ``results.csv`` file, a grid directory (its ``runs/``, which are fresher than its
    results.csv while the grid runs; else its results.csv) or a single run directory (its progress.csv).
    Adds the ``variant`` column (see ``add_variant``)."""
    path = Path(path)
    if path.is_file():
        frame = pd.read_csv(path)
    elif run_directories(path):  # the runs themselves: fresher than results.csv while a grid is running
        frame = collect_runs(path)
    elif (path / RESULTS_FILE).exists():
        frame = pd.read_csv(path / RESULTS_FILE)
    elif (path / PROGRESS_FILE).exists():
        frame = load_run(path)
    else:
        raise ResultsError(f"no results at {str(path)!r}; valid: a results.csv file, a grid directory (with "
                           f"{RESULTS_FILE} or {RUNS_FOLDER}/) or a run directory (with {PROGRESS_FILE})")
    missing = [c for c in ("algo", "task", "seed", *CORE_METRICS) if c not in frame.columns]
    if missing:
        raise ResultsError(f"results at {str(path)!r} lack the columns {missing}")
    return add_variant(frame)


def variant_label(algo: str, solver: object) -> str:
    """The curve label of a run: the algorithm, plus the solver backend where the solver axis applies."""
    solver = "" if pd.isna(solver) else str(solver)
    return algo if solver in ("", NO_SOLVER) else f"{algo}/{solver}"


def add_variant(frame: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``frame`` with ``variant`` = algo or algo/solver (the grouping key of every analysis)."""
    frame = frame.copy()
    solver = frame["solver"] if "solver" in frame.columns else pd.Series([NO_SOLVER] * len(frame))
    frame["variant"] = [variant_label(str(a), s) for a, s in zip(frame["algo"], solver, strict=True)]
    return frame


def has_values(frame: pd.DataFrame, column: str) -> bool:
    """True when ``column`` exists and holds at least one non-missing value."""
    return column in frame.columns and bool(frame[column].notna().any())


def numeric(frame: pd.DataFrame, column: str) -> pd.Series:
    """``column`` as floats (missing values and text become NaN)."""
    return pd.to_numeric(frame[column], errors="coerce").astype(float)
