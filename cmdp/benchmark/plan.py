"""Planning a benchmark grid: the grid (``Grid``, from a TOML/JSON file or the command line) expanded into
fully resolved cells (``Cell``), one training run each, with every setting checked before anything runs.

Settings reach a cell in layers, later ones winning: the grid's ``settings``, its ``task_settings[task]``,
its ``algo_settings[algo]``, then the command line's ``--set``. A key is a TrainConfig field or a field of an
algorithm's Config; a shared (non-algorithm-specific) key that only some algorithms of the grid have is given
to those and skipped for the others. The solver backend is an axis only for the algorithms that solve a
subproblem (``Algorithm.uses_solver``); the others get one cell per (task, seed) with solver ``none``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.results import NO_SOLVER
from cmdp.compat import tomllib
from cmdp.errors import BadInputError, choice_error
from cmdp.run_files import RUNS_FOLDER

# Set by the grid axes, never by a setting.
RESERVED_KEYS = {"algo": "algos", "task": "tasks", "seed": "seeds", "solver": "solvers", "out": "--out"}
GRID_FILE_KEYS = ("algos", "tasks", "seeds", "solvers", "total_steps", "settings", "task_settings",
                  "algo_settings")


@dataclass
class Grid:
    """What to run. ``settings`` apply to every cell; ``task_settings`` / ``algo_settings`` map a task / an
    algorithm to settings for its cells only (see the module doc for the order)."""

    algos: list[str]
    tasks: list[str]
    seeds: list[int] = field(default_factory=lambda: [0])
    solvers: list[str] = field(default_factory=lambda: ["analytic"])
    total_steps: int | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    task_settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    algo_settings: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Cell:
    """One run of the grid, fully resolved: ``train`` and ``algo_config`` are the keyword values of
    TrainConfig and of the algorithm's Config (``out`` = ``run_dir``). ``trust_checkpoint`` lets its resume
    read a checkpoint of arbitrary pickled objects (an older cmdp's; see :mod:`cmdp.checkpoint`)."""

    algo: str
    task: str
    solver: str
    seed: int
    run_dir: str
    train: dict[str, Any]
    algo_config: dict[str, Any]
    skipped_settings: tuple[str, ...] = ()
    trust_checkpoint: bool = False

    @property
    def name(self) -> str:
        return Path(self.run_dir).name


def cell_name(algo: str, task: str, solver: str, seed: int) -> str:
    return f"{algo}-{task}-{solver}-seed{seed}"


def _unique(items: Iterable) -> list:
    return list(dict.fromkeys(items))


def load_grid_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML or JSON grid file (keys: ``GRID_FILE_KEYS``); unknown keys are refused."""
    path = Path(path)
    if not path.exists():
        raise BadInputError(f"grid file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text()) if path.suffix == ".toml" else json.loads(path.read_text())
    except (ValueError, tomllib.TOMLDecodeError) as err:
        kind = path.suffix[1:] or "JSON"
        raise BadInputError(f"grid file {str(path)!r} is not valid {kind}: {err}") from None
    unknown = sorted(set(data) - set(GRID_FILE_KEYS))
    if unknown:
        raise BadInputError(f"unknown grid file key(s) {unknown} in {str(path)!r}; "
                            f"valid: {', '.join(GRID_FILE_KEYS)}")
    return data


def parse_assignments(items: Iterable[str]) -> dict[str, str]:
    """``["update_iters=2", "target-kl=0.01"]`` -> ``{"update_iters": "2", "target_kl": "0.01"}`` (values are
    coerced to the field types when the configs are built)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BadInputError(f"bad --set {item!r}; valid: key=value, e.g. update_iters=2")
        out[key.strip().replace("-", "_")] = value.strip()
    return out


def _field_names(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _algo_fields(algos: list[str]) -> tuple[dict[str, set[str] | Exception], set[str]]:
    """Each algorithm's Config field names (or the error that importing it raised), and the names of those
    that solve a subproblem (``Algorithm.uses_solver``)."""
    from cmdp.algorithms import algorithm_class

    found: dict[str, set[str] | Exception] = {}
    uses_solver = set()
    for algo in algos:
        try:
            cls = algorithm_class(algo)
        except BadInputError:
            raise
        except Exception as err:  # noqa: BLE001 (an algorithm that cannot load fails its own cells only)
            found[algo] = err
            continue
        found[algo] = _field_names(cls.Config)
        if cls.uses_solver:
            uses_solver.add(algo)
    return found, uses_solver


def _loaded_fields(found: set[str] | Exception) -> set[str]:
    """An algorithm's Config field names from ``_algo_fields``; none when its import failed."""
    return found if isinstance(found, set) else set()


def _check_keys(layer: dict[str, Any], where: str, valid: set[str]) -> None:
    for key in layer:
        if key in RESERVED_KEYS:
            raise BadInputError(f"{where}: {key!r} is a grid axis; set it with {RESERVED_KEYS[key]!r}")
        if key not in valid:
            raise choice_error(f"setting in {where}", key, sorted(valid))


def plan_cells(grid: Grid, out_dir: str | Path, cli_settings: dict[str, Any] | None = None) -> list[Cell]:
    """Expand the grid into cells with resolved settings. Refuses (BadInputError) unknown algorithms,
    solver backends and setting keys, naming the valid ones. Tasks are checked per cell (``precheck``)."""
    from cmdp.algorithms import ALGORITHMS
    from cmdp.config import SOLVER_SETTINGS, TrainConfig
    from cmdp.solvers.registry import BACKEND_MODULES

    algos, tasks, seeds = _unique(grid.algos), _unique(grid.tasks), _unique(int(s) for s in grid.seeds)
    solvers = _unique(grid.solvers) or ["analytic"]
    for what, axis in (("algorithms", algos), ("tasks", tasks), ("seeds", seeds)):
        if not axis:
            raise BadInputError(f"the grid has no {what}; give at least one")
    for algo in algos:
        if algo not in ALGORITHMS:
            raise choice_error("algorithm", algo, list(ALGORITHMS))
    for solver in solvers:
        if solver not in BACKEND_MODULES:
            raise choice_error("solver backend", solver, list(BACKEND_MODULES))
    train_keys = _field_names(TrainConfig)
    fields, solver_algos = _algo_fields(algos)
    known = train_keys.union(*(_loaded_fields(f) for f in fields.values()))
    cli_settings = dict(cli_settings or {})
    _check_keys(grid.settings, "settings", known)
    _check_keys(cli_settings, "--set", known)
    for task, layer in grid.task_settings.items():
        _check_keys(layer, f"task_settings[{task!r}]", known)
    for algo, layer in grid.algo_settings.items():
        if algo not in algos:
            raise choice_error("algorithm in algo_settings (not in the grid's algos)", algo, algos)
        valid = train_keys | _loaded_fields(fields[algo])
        _check_keys(layer, f"algo_settings[{algo!r}]", valid)

    runs = Path(out_dir) / RUNS_FOLDER
    cells = []
    for algo in algos:
        algo_keys = _loaded_fields(fields[algo])
        for task in tasks:
            merged = {**grid.settings, **grid.task_settings.get(task, {}), **grid.algo_settings.get(algo, {}),
                      **cli_settings}
            takes = train_keys if algo in solver_algos else train_keys - set(SOLVER_SETTINGS)
            train = {k: v for k, v in merged.items() if k in takes}
            algo_config = {k: v for k, v in merged.items() if k in algo_keys and k not in train_keys}
            skipped = tuple(sorted(k for k in merged if k not in takes and k not in algo_keys))
            base_steps = {"total_steps": grid.total_steps} if grid.total_steps is not None else {}
            train = {"progress_bar": False, "tensorboard": False, **base_steps, **train}
            for solver in (solvers if algo in solver_algos else [NO_SOLVER]):
                for seed in seeds:
                    run_dir = runs / cell_name(algo, task, solver, seed)
                    values = {**train, "algo": algo, "task": task, "seed": seed, "out": str(run_dir)}
                    if solver != NO_SOLVER:
                        values["solver"] = solver
                    cells.append(Cell(algo, task, solver, seed, str(run_dir), values, dict(algo_config),
                                      skipped))
    return cells


def build_configs(cell: Cell) -> tuple[Any, Any]:
    """The cell's (TrainConfig, algorithm Config), validated (BadInputError names a bad value)."""
    from cmdp.algorithms import algorithm_class, check_configs
    from cmdp.config import TrainConfig, build

    train = build(TrainConfig, cell.train)
    algo = build(algorithm_class(cell.algo).Config, cell.algo_config)
    check_configs(train, algo)
    return train, algo
