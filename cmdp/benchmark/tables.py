"""The grid's tables, rebuilt from the run directories after every run of ``cmdp benchmark``:

    DIR/results.csv                            the tidy table: run config columns + every per-epoch metric
    DIR/summary.csv                            one row per cell: status (done/skipped/failed), time, error
"""

from __future__ import annotations

from pathlib import Path

from analysis.results import CONFIG_COLUMNS, CORE_METRICS, load_run
from cmdp.benchmark.cells import CellResult
from cmdp.benchmark.plan import Cell
from cmdp.run_files import RESULTS_FILE, SUMMARY_FILE


def write_results_table(cells: list[Cell], out_dir: Path) -> Path:
    """DIR/results.csv: the tidy rows of every cell's progress (config columns first)."""
    import pandas as pd

    frames = [f for f in (load_run(Path(c.run_dir)) for c in cells) if len(f)]
    empty = pd.DataFrame(columns=[*CONFIG_COLUMNS, *CORE_METRICS])
    table = pd.concat(frames, ignore_index=True, sort=False) if frames else empty
    path = out_dir / RESULTS_FILE
    table.to_csv(path, index=False)
    return path


def write_summary(cells: list[Cell], results: list[CellResult], out_dir: Path) -> Path:
    """DIR/summary.csv: name, algo, task, solver, seed, status, wall_time (s), error (one line)."""
    import pandas as pd

    columns = ["name", "algo", "task", "solver", "seed", "status", "wall_time", "error"]
    rows = [[c.name, c.algo, c.task, c.solver, c.seed, r.status, round(r.wall_time, 3),
             r.error.splitlines()[0] if r.error else ""] for c, r in zip(cells, results, strict=True)]
    path = out_dir / SUMMARY_FILE
    pd.DataFrame(rows, columns=columns).to_csv(path, index=False)
    return path
