"""The benchmark grid: algorithms x tasks x solver backends x seeds, each cell one resumable training run.

    DIR/runs/<algo>-<task>-<solver>-seed<k>/   one run (config.json, progress.csv, checkpoints/, cell.json,
                                               log.txt, DONE.json when finished or error.txt when failed)
    DIR/results.csv                            the tidy table: run config columns + every per-epoch metric
    DIR/summary.csv                            one row per cell: status (done/skipped/failed), time, error

The package follows a grid's data flow, a module each:

    plan       Grid (a file and flags) -> checked, fully resolved Cells (``plan_cells``, ``build_configs``)
    cells      one Cell: finished already? (``cell_state``); train it, resuming (``execute``)
    executors  many Cells: a local process pool (``run_local``) or Ray (``run_ray``), and ``run_benchmark``
    tables     the run directories -> DIR/results.csv and DIR/summary.csv

Everything a caller needs is importable from ``cmdp.benchmark`` itself (``cmdp benchmark`` is the command
line: cmdp/commands/benchmark.py).
"""

from cmdp.benchmark.cells import COSMETIC_KEYS, CellResult, cell_state, execute
from cmdp.benchmark.executors import (
    BACKENDS,
    MAX_ATTEMPTS,
    BenchmarkOutcome,
    Report,
    RunFn,
    default_workers,
    run_benchmark,
    run_local,
    run_ray,
)
from cmdp.benchmark.plan import (
    GRID_FILE_KEYS,
    RESERVED_KEYS,
    Cell,
    Grid,
    build_configs,
    cell_name,
    load_grid_file,
    parse_assignments,
    plan_cells,
)
from cmdp.benchmark.tables import write_results_table, write_summary

__all__ = [
    "BACKENDS",
    "COSMETIC_KEYS",
    "GRID_FILE_KEYS",
    "MAX_ATTEMPTS",
    "RESERVED_KEYS",
    "BenchmarkOutcome",
    "Cell",
    "CellResult",
    "Grid",
    "Report",
    "RunFn",
    "build_configs",
    "cell_name",
    "cell_state",
    "default_workers",
    "execute",
    "load_grid_file",
    "parse_assignments",
    "plan_cells",
    "run_benchmark",
    "run_local",
    "run_ray",
    "write_results_table",
    "write_summary",
]
