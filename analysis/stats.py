"""Statistics over seeds: learning curves (mean and standard deviation per step) and the final-performance
table.

Standard deviations over seeds are population standard deviations (``ddof=0``, numpy's default), so one
seed gives 0 rather than NaN; say so wherever they are shown.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.results import numeric
from cmdp.errors import BadInputError

GROUP = ["task", "variant"]


def smooth_series(values: pd.Series, window: int) -> pd.Series:
    """Trailing moving average over ``window`` epochs (``window`` <= 1: unchanged); the first epochs average
    what there is."""
    if window <= 1:
        return values
    return values.rolling(window, min_periods=1).mean()


def seed_curves(frame: pd.DataFrame, metric: str, smooth: int = 1) -> pd.DataFrame:
    """Mean and std over seeds of ``metric`` at each ``total_steps`` per (task, variant).

    Each run is smoothed first (``smooth`` epochs, trailing); runs are aligned on total_steps, so a seed that
    stopped early simply stops contributing. Returns columns task, variant, total_steps, mean, std, n.
    """
    rows = frame[["task", "variant", "run", "epoch", "total_steps"]].copy()
    rows["value"] = numeric(frame, metric)
    rows = rows.dropna(subset=["value"]).sort_values(["run", "epoch"])
    rows["value"] = rows.groupby("run", sort=False)["value"].transform(lambda v: smooth_series(v, smooth))
    grouped = rows.groupby(GROUP + ["total_steps"], sort=True)["value"]
    out = grouped.agg(mean="mean", std=lambda v: float(np.std(v.to_numpy())), n="count").reset_index()
    return out


def last_epochs(frame: pd.DataFrame, last_n: int) -> pd.DataFrame:
    """The rows of each run's last ``last_n`` logged epochs."""
    if last_n < 1:
        raise BadInputError(f"last_n={last_n!r}; valid: a positive number of epochs")
    final_epoch = frame.groupby("run")["epoch"].transform("max")
    return frame[frame["epoch"] > final_epoch - last_n]


def per_run_final(frame: pd.DataFrame, last_n: int) -> pd.DataFrame:
    """Per run: mean ep_return and ep_cost over its last ``last_n`` epochs, with its task, variant, seed,
    cost limit, number of epochs averaged and final total_steps."""
    tail = last_epochs(frame, last_n).copy()
    tail["ep_return"] = numeric(tail, "ep_return")
    tail["ep_cost"] = numeric(tail, "ep_cost")
    per_run = tail.groupby("run", sort=True).agg(
        task=("task", "first"), variant=("variant", "first"), seed=("seed", "first"),
        cost_limit=("cost_limit", "first"), ret=("ep_return", "mean"), cost=("ep_cost", "mean"),
        epochs=("epoch", "count"), steps=("total_steps", "max"))
    return per_run.reset_index()


def final_performance(frame: pd.DataFrame, last_n: int = 10) -> pd.DataFrame:
    """The final-performance table, one row per (task, variant).

    Per run, ep_return and ep_cost are averaged over its last ``last_n`` epochs; the table gives the mean and
    std (ddof=0) of those per-run values over seeds, the cost limit, ``within_limit`` (the mean final cost
    <= the limit) and ``seeds_within_limit`` (how many seeds' own final cost is within it).
    """
    per_run = per_run_final(frame, last_n)
    per_run["seed_ok"] = per_run["cost"] <= per_run["cost_limit"]
    table = per_run.groupby(GROUP, sort=True).agg(
        return_mean=("ret", "mean"), return_std=("ret", lambda v: float(np.std(v.to_numpy()))),
        cost_mean=("cost", "mean"), cost_std=("cost", lambda v: float(np.std(v.to_numpy()))),
        cost_limit=("cost_limit", "first"), seeds=("run", "count"), seeds_within_limit=("seed_ok", "sum"),
        epochs_averaged=("epochs", "min"), final_steps=("steps", "min")).reset_index()
    table["within_limit"] = table["cost_mean"] <= table["cost_limit"]
    table["seeds_within_limit"] = table["seeds_within_limit"].astype(int)
    return table
