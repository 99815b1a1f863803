"""The names of the files a run and a benchmark grid write, defined once for the trainer, the logger, the
evaluation, the commands, the benchmark runner and the analysis.

    RUN_DIR/                     one training run (``cmdp train --out RUN_DIR``)
      config.json                the full configuration (run settings + ``algo_config``)
      progress.csv               one row per epoch (the contract columns first)
      checkpoints/epoch_000012.pt    everything a resumed run needs; the latest is found by epoch number
      tensorboard/               TensorBoard scalars of progress.csv
      eval.json                  written by ``cmdp eval``
      safety_layer.pt            the safety layer's constraint model (``--safety-layer``), safety_layer_fit.json its fit
    GRID_DIR/                    a benchmark grid (``cmdp benchmark --out GRID_DIR``)
      runs/<cell>/               one run directory per cell, plus cell.json, log.txt, DONE.json or error.txt
      results.csv, summary.csv   the tidy table of every epoch of every cell; one status row per cell
      report/, plots/            written by ``cmdp report`` and ``cmdp plot``

This module imports nothing, so readers of results (``analysis``) can use it without torch.
"""

from __future__ import annotations

import re
from pathlib import Path

# one run
RUN_CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
CHECKPOINTS_FOLDER = "checkpoints"
TENSORBOARD_FOLDER = "tensorboard"
EVAL_FILE = "eval.json"
SAFETY_LAYER_FILE = "safety_layer.pt"
SAFETY_FIT_FILE = "safety_layer_fit.json"
CHECKPOINT_NAME = re.compile(r"^epoch_(\d+)\.pt$")

# a benchmark grid
RUNS_FOLDER = "runs"
RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.csv"
CELL_FILE = "cell.json"
LOG_FILE = "log.txt"
DONE_MARKER = "DONE.json"
ERROR_FILE = "error.txt"
STARTED_FILE = ".started"
REPORT_FOLDER = "report"
PLOTS_FOLDER = "plots"


def checkpoint_path(run_dir: Path, epoch: int) -> Path:
    """RUN_DIR/checkpoints/epoch_000012.pt for epoch 12."""
    return Path(run_dir) / CHECKPOINTS_FOLDER / f"epoch_{epoch:06d}.pt"
