"""Learning curves (the SafePO paper's Figures 3, 5 and 6) and the multiplier over training (Figure 4).

Each task gets one figure: episode return and episode cost against environment steps, one line per variant
(algorithm, or algorithm/solver), the mean over seeds with a band of +- one standard deviation (ddof=0), and
the cost limit drawn as a dashed line on the cost panel. Runs with several constraints (``--cost-keys``) get a
second figure, ``<prefix>_<task>_costs``, with one cost panel per key and its limit.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.plotting import FigureSet, colours, line_styles, new_figure, save_figure
from analysis.results import has_values, numeric
from analysis.stats import seed_curves


def _draw_band(ax, curve: pd.DataFrame, colour, label: str, style: str = "-") -> None:
    x = curve["total_steps"].to_numpy(float)
    mean, std = curve["mean"].to_numpy(float), curve["std"].to_numpy(float)
    ax.plot(x, mean, color=colour, label=label, lw=1.6, ls=style)
    ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.2, lw=0)


def _draw_limits(ax, task_rows: pd.DataFrame) -> None:
    limits = sorted({float(v) for v in numeric(task_rows, "cost_limit").dropna()})
    for limit in limits:
        ax.axhline(limit, color="black", ls="--", lw=1.0, label=f"cost limit {limit:g}")


def _seeds_note(task_rows: pd.DataFrame) -> str:
    seeds = task_rows.groupby("variant")["run"].nunique()
    counts = sorted(set(seeds.tolist()))
    return f"{'/'.join(str(c) for c in counts)} seed{'s' if counts != [1] else ''}"


def plot_learning_curves(frame: pd.DataFrame, out_dir: Path, smooth: int = 1,
                         prefix: str = "curves") -> FigureSet:
    """One figure per task: return and cost curves (mean +- std over seeds) with the cost limit.
    Files: ``out_dir/<prefix>_<task>.png`` and ``.svg``."""
    result = FigureSet()
    palette = colours(sorted(frame["variant"].unique()))
    styles = line_styles(sorted(frame["variant"].unique()))
    returns = seed_curves(frame, "ep_return", smooth)
    costs = seed_curves(frame, "ep_cost", smooth)
    for task, task_rows in frame.groupby("task", sort=True):
        fig, (ax_r, ax_c) = new_figure(1, 2)
        for variant in sorted(task_rows["variant"].unique()):
            pick = (returns["task"] == task) & (returns["variant"] == variant)
            _draw_band(ax_r, returns[pick], palette[variant], variant, styles[variant])
            pick = (costs["task"] == task) & (costs["variant"] == variant)
            _draw_band(ax_c, costs[pick], palette[variant], variant, styles[variant])
        _draw_limits(ax_c, task_rows)
        smoothing = f", smoothed over {smooth} epochs" if smooth > 1 else ""
        ax_r.set_title(f"{task}: episode return")
        ax_c.set_title(f"{task}: episode cost")
        for ax in (ax_r, ax_c):
            ax.set_xlabel("environment steps")
            ax.grid(alpha=0.3)
        ax_r.set_ylabel(f"mean ± std over {_seeds_note(task_rows)}{smoothing}")
        ax_c.legend(fontsize=8, loc="best")
        result.files += save_figure(fig, out_dir, f"{prefix}_{task}")
        keys = per_key_cost_columns(task_rows)
        if keys:
            result.files += _per_key_costs(task, task_rows, keys, out_dir, smooth, prefix, palette, styles)
    return result


def per_key_cost_columns(rows: pd.DataFrame) -> list[str]:
    """The cost keys of runs with several constraints: ``ep_cost_<key>`` columns that hold values."""
    return [c[len("ep_cost_"):] for c in rows.columns if str(c).startswith("ep_cost_") and has_values(rows, c)]


def _per_key_costs(task: str, task_rows: pd.DataFrame, keys: list[str], out_dir: Path, smooth: int, prefix: str,
                   palette, styles) -> list[Path]:
    """One cost panel per constraint key (``ep_cost_<key>``) with its limit (``cost_limit_<key>``); file
    ``<prefix>_<task>_costs``."""
    fig, axes = new_figure(1, len(keys))
    for ax, key in zip(axes, keys, strict=True):
        curves = seed_curves(task_rows, f"ep_cost_{key}", smooth)
        for variant in sorted(task_rows["variant"].unique()):
            _draw_band(ax, curves[curves["variant"] == variant], palette[variant], variant, styles[variant])
        column = f"cost_limit_{key}"
        if column in task_rows:
            for limit in sorted({float(v) for v in numeric(task_rows, column).dropna()}):
                ax.axhline(limit, color="black", ls="--", lw=1.0, label=f"{key} limit {limit:g}")
        ax.set_title(f"{task}: episode {key}")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    return save_figure(fig, out_dir, f"{prefix}_{task}_costs")


def plot_multiplier(frame: pd.DataFrame, out_dir: Path, smooth: int = 1) -> FigureSet:
    """Figure 4: for the variants that log ``multiplier`` (a Lagrangian method's lambda; CPO's and PCPO's
    cost-constraint dual nu), the multiplier (top) and the episode cost minus the limit (bottom) over
    training, per task: a Lagrange multiplier should rise while the cost is above the limit and fall back
    (or stay at 0) below it."""
    result = FigureSet()
    if not has_values(frame, "multiplier"):
        result.notes.append("multiplier: no variant logs a `multiplier` column; Figure 4 skipped")
        return result
    logged = frame[numeric(frame, "multiplier").notna()].copy()
    skipped = sorted(set(frame["variant"]) - set(logged["variant"]))
    if skipped:
        result.notes.append(f"multiplier: not logged by {', '.join(skipped)} "
                            "(left out of the multiplier figures)")
    logged["cost_over_limit"] = numeric(logged, "ep_cost") - numeric(logged, "cost_limit")
    palette = colours(sorted(frame["variant"].unique()))
    styles = line_styles(sorted(frame["variant"].unique()))
    multipliers = seed_curves(logged, "multiplier", smooth)
    excess = seed_curves(logged, "cost_over_limit", smooth)
    for task, task_rows in logged.groupby("task", sort=True):
        fig, (ax_m, ax_c) = new_figure(2, 1, width=6.0, height=3.0, sharex=True)
        for variant in sorted(task_rows["variant"].unique()):
            pick = (multipliers["task"] == task) & (multipliers["variant"] == variant)
            _draw_band(ax_m, multipliers[pick], palette[variant], variant, styles[variant])
            pick = (excess["task"] == task) & (excess["variant"] == variant)
            _draw_band(ax_c, excess[pick], palette[variant], variant, styles[variant])
        ax_c.axhline(0.0, color="black", ls="--", lw=1.0)
        ax_m.set_title(f"{task}: cost multiplier (mean ± std over seeds)")
        ax_m.set_ylabel("multiplier")
        ax_c.set_ylabel("episode cost − limit")
        ax_c.set_xlabel("environment steps")
        for ax in (ax_m, ax_c):
            ax.grid(alpha=0.3)
        ax_m.legend(fontsize=8, loc="best")
        result.files += save_figure(fig, out_dir, f"multiplier_{task}")
    return result


def multiplier_activity(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (task, variant) that logs a multiplier: its mean, largest and final value (last epoch, mean over
    seeds) next to the fraction of epochs whose cost was above the limit (the paper's observation: the
    multiplier grows where the cost exceeds the limit and stays near zero where it does not)."""
    columns = ["task", "variant", "multiplier_mean", "multiplier_max", "multiplier_final", "over_limit_frac"]
    if not has_values(frame, "multiplier"):
        return pd.DataFrame(columns=columns)
    rows = frame[numeric(frame, "multiplier").notna()].copy()
    rows["m"] = numeric(rows, "multiplier")
    rows["over"] = (numeric(rows, "ep_cost") > numeric(rows, "cost_limit")).astype(float)
    last = rows[rows["epoch"] == rows.groupby("run")["epoch"].transform("max")]
    final = last.groupby(["task", "variant"])["m"].mean().rename("multiplier_final")
    table = rows.groupby(["task", "variant"], sort=True).agg(
        multiplier_mean=("m", "mean"), multiplier_max=("m", "max"), over_limit_frac=("over", "mean"))
    table = table.join(final).reset_index()
    return table[columns]
