"""One cell of a benchmark grid: whether it already finished (``cell_state``) and training it, resuming
from its last checkpoint (``execute``, the worker function of every executor).

    DIR/runs/<algo>-<task>-<solver>-seed<k>/   one run (config.json, progress.csv, checkpoints/, cell.json,
                                               log.txt, DONE.json when finished or error.txt when failed)
"""

from __future__ import annotations

import contextlib
import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cmdp.benchmark.plan import Cell, build_configs
from cmdp.errors import BadInputError
from cmdp.run_files import CELL_FILE, DONE_MARKER, ERROR_FILE, LOG_FILE, RUN_CONFIG_FILE, STARTED_FILE

# Settings that change how a run reports, not what it computes: a restart may change them freely.
COSMETIC_KEYS = ("progress_bar", "tensorboard", "torch_threads", "checkpoint_every", "out", "vector_mode")


@dataclass
class CellResult:
    """How a cell ended: ``done`` (trained now), ``skipped`` (already finished) or ``failed`` (``error``)."""

    name: str
    status: str
    wall_time: float = 0.0
    error: str = ""


def _resolved(train: Any, algo: Any) -> dict[str, Any]:
    from cmdp.config import to_dict

    return {**to_dict(train), "algo_config": to_dict(algo)}


def _config_differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    """Keys (``algo_config.x`` for the algorithm's) whose values differ, ignoring cosmetic ones and
    total_steps (a longer budget extends a run)."""
    ignore = set(COSMETIC_KEYS) | {"total_steps", "algo_config"}
    diffs = [k for k in sorted(set(saved) | set(wanted)) if k not in ignore and saved.get(k) != wanted.get(k)]
    saved_algo, wanted_algo = saved.get("algo_config", {}), wanted.get("algo_config", {})
    diffs += [f"algo_config.{k}" for k in sorted(set(saved_algo) | set(wanted_algo))
              if saved_algo.get(k) != wanted_algo.get(k)]
    return diffs


def cell_state(cell: Cell) -> str:
    """``done`` when the cell's run already finished with this configuration and budget, ``pending``
    otherwise. Raises BadInputError when its directory holds a different run (other settings, or more
    steps than asked)."""
    from cmdp.checkpoint import latest_checkpoint
    from cmdp.config import current_keys
    from cmdp.trainer import plan_epochs

    train, algo = build_configs(cell)
    run_dir = Path(cell.run_dir)
    saved_path = run_dir / RUN_CONFIG_FILE
    if not saved_path.exists():
        return "pending"
    saved, wanted = json.loads(saved_path.read_text()), _resolved(train, algo)
    saved["algo_config"] = current_keys(type(algo), saved.get("algo_config", {}))  # settings renamed since
    diffs = _config_differences(saved, wanted)
    if diffs:
        raise BadInputError(f"{run_dir} holds a run with other settings ({', '.join(diffs)}); "
                            "use another --out or delete that directory")
    epochs = plan_epochs(train).epochs
    marker = run_dir / DONE_MARKER
    if marker.exists():
        done_epochs = int(json.loads(marker.read_text()).get("epochs", -1))
        if done_epochs == epochs:
            return "done"
        if done_epochs > epochs:
            raise BadInputError(f"{run_dir} already holds {done_epochs} epochs, more than the {epochs} "
                                f"asked for; use another --out or total_steps >= {saved['total_steps']}")
        marker.unlink()  # a longer budget: continue the finished run from its last checkpoint
        return "pending"
    latest = latest_checkpoint(run_dir)
    if latest is not None and latest[0] == epochs:  # killed between its last checkpoint and the marker
        _write_marker(run_dir, epochs, train.total_steps, 0.0)
        return "done"
    return "pending"


def _write_marker(run_dir: Path, epochs: int, total_steps: int, wall_time: float) -> None:
    data = {"epochs": epochs, "total_steps": total_steps, "wall_time": wall_time, "finished": time.time()}
    (run_dir / DONE_MARKER).write_text(json.dumps(data, indent=2) + "\n")


def record_failure(run_dir: Path, text: str) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ERROR_FILE).write_text(text)


def execute(cell: Cell, token: str = "") -> CellResult:
    """Train one cell (resuming from its last checkpoint) in this process; the worker function of both
    backends. Never raises for a failed run: the traceback goes to RUN_DIR/error.txt and into the result."""
    from cmdp.trainer import plan_epochs, train

    start = time.perf_counter()
    run_dir = Path(cell.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / STARTED_FILE).write_text(token)
    (run_dir / ERROR_FILE).unlink(missing_ok=True)
    meta = {"algo": cell.algo, "task": cell.task, "solver": cell.solver, "seed": cell.seed,
            "skipped_settings": list(cell.skipped_settings)}
    (run_dir / CELL_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    try:
        train_cfg, algo_cfg = build_configs(cell)
        with open(run_dir / LOG_FILE, "a") as log:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                train(train_cfg, algo_cfg, resume=True, trust_checkpoint=cell.trust_checkpoint)
        wall = time.perf_counter() - start
        _write_marker(run_dir, plan_epochs(train_cfg).epochs, train_cfg.total_steps, wall)
        return CellResult(cell.name, "done", wall)
    except Exception as err:  # noqa: BLE001 (one failed run must not stop the grid)
        record_failure(run_dir, traceback.format_exc())
        return CellResult(cell.name, "failed", time.perf_counter() - start, f"{type(err).__name__}: {err}")
