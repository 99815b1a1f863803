"""The anchors' published and measured figures (``docs/results/anchors/``; sources in its README), read so
that a report can print them beside cmdp's own.

- ``published_results()``: final return and cost per (source, algo, task) with their budget and seeds
  (OmniSafe's 1e7-step on-policy table);
- ``measured_speed()``: wall time of whole training processes of SafePO and OmniSafe per (library, algo,
  task, total_steps), with steps/s.
Algorithm names are cmdp's. A missing folder gives empty tables (the report then says no anchor is known).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from cmdp.errors import ResultsError

ANCHOR_DIR = Path(__file__).resolve().parents[1] / "docs" / "results" / "anchors"
RESULTS_FILE = "omnisafe_on_policy_1e7.csv"
SPEED_FILE = "speed.csv"
RESULT_COLUMNS = ("source", "algo", "task", "total_steps", "seeds", "cost_limit", "return_mean", "return_std",
                  "cost_mean", "cost_std")
SPEED_COLUMNS = ("library", "algo", "task", "total_steps", "wall_s", "what", "machine", "steps_per_s")


def _read(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    if not path.exists():
        return pd.DataFrame(columns=list(columns))
    frame = pd.read_csv(path)
    missing = [c for c in columns if c not in frame.columns and c != "steps_per_s"]
    if missing:
        raise ResultsError(f"anchor file {path.name} lacks the columns {missing}")
    return frame


def published_results(folder: Path | None = None) -> pd.DataFrame:
    """Every published anchor result (columns ``RESULT_COLUMNS``) of ``folder``/``RESULTS_FILE``."""
    folder = Path(folder) if folder is not None else ANCHOR_DIR
    return _read(folder / RESULTS_FILE, RESULT_COLUMNS)


def measured_speed(folder: Path | None = None) -> pd.DataFrame:
    """The anchors' measured wall times (columns ``SPEED_COLUMNS``; steps_per_s = total_steps / wall_s)."""
    folder = Path(folder) if folder is not None else ANCHOR_DIR
    frame = _read(folder / SPEED_FILE, SPEED_COLUMNS)
    frame["steps_per_s"] = pd.to_numeric(frame["total_steps"]) / pd.to_numeric(frame["wall_s"])
    return frame
