"""The approximation-error study: how far the convex models that CPO, PCPO and TRPO-Lagrangian optimise
(linear reward and cost surrogates, quadratic KL) are from what their steps did, next to how far every
algorithm (the first-order ones included) moves the policy and the cost.

It reads the per-update bookkeeping columns of ``progress.csv`` (one update per epoch row): the predictions
for the full step x, ``surr_reward_pred`` (g.x), ``surr_cost_pred`` (b.x), ``kl_pred`` (1/2 x'Hx, damped H)
and ``kl_pred_fisher`` (undamped); what was measured at the full step, ``surr_reward_full``,
``surr_cost_full``, ``kl_full``; what was measured after the line search, ``surr_reward_actual``,
``surr_cost_actual``, ``kl``; and ``ls_steps``, ``ls_accepted``, ``ls_fraction`` (share of the full step
kept), ``ls_reject``, ``case``, ``solve_time``, ``solver_backend``, ``solver_disagreement``, ``skip_reason``,
``cost_horizon`` (T: a per-step cost change times T is an episode-cost change).

Two comparisons per quantity (reward, cost, kl, kl_fisher):
- full step (the model's own error): prediction against the value measured at the full step;
- applied step: the prediction scaled to the step kept (times ls_fraction, squared for the KL) against the
  value after the line search, over accepted updates. Without ``ls_fraction``: the accepted updates that kept
  the full step (``ls_steps == 0``); without line-search columns: every update.
Each gives, over updates with |prediction| > 1e-12, the median of measured / predicted (``ratio``), the median
of |measured - predicted| / |predicted| (``relerr``) and, for reward and cost, the share of updates where the
two have one sign (``sign``). A variant that does not log a column gets NaN; a panel nobody logged is skipped
with a note.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.plotting import FigureSet, colours, line_styles, new_figure, save_figure
from analysis.results import has_values, numeric
from analysis.stats import seed_curves
from cmdp.errors import BadInputError

TINY = 1e-12
GROUP = ["task", "variant"]
COMPARISONS = ("full", "applied")


@dataclass(frozen=True)
class Quantity:
    """A modelled quantity: its prediction column, measured at the full step, measured after the line
    search, and how it scales with the step (1: linear, 2: quadratic)."""

    name: str
    pred: str
    full: str
    actual: str
    power: int


QUANTITIES = (Quantity("reward", "surr_reward_pred", "surr_reward_full", "surr_reward_actual", 1),
              Quantity("cost", "surr_cost_pred", "surr_cost_full", "surr_cost_actual", 1),
              Quantity("kl", "kl_pred", "kl_full", "kl", 2),
              Quantity("kl_fisher", "kl_pred_fisher", "kl_full", "kl", 2))
PREDICTION_COLUMNS = tuple(q.pred for q in QUANTITIES)
PER_CONSTRAINT_PREFIX = "surr_cost_pred_"


def quantities(frame: pd.DataFrame) -> tuple[Quantity, ...]:
    """QUANTITIES, then one ``cost_<key>`` quantity per constraint of the runs with several (``--cost-keys``):
    b_i.x (``surr_cost_pred_<key>``) against ``surr_cost_full_<key>`` and ``surr_cost_actual_<key>``."""
    keys = [c[len(PER_CONSTRAINT_PREFIX):] for c in frame.columns if str(c).startswith(PER_CONSTRAINT_PREFIX)]
    return QUANTITIES + tuple(Quantity(f"cost_{k}", f"surr_cost_pred_{k}", f"surr_cost_full_{k}",
                                       f"surr_cost_actual_{k}", 1) for k in keys)


def prediction_stats(pred: np.ndarray, measured: np.ndarray) -> dict[str, float]:
    """n (usable pairs), ratio (median measured / pred), relerr (median |measured - pred| / |pred|) over the
    pairs with finite values and |pred| > 1e-12, and sign (share with sign(measured) == sign(pred))."""
    pred, measured = np.asarray(pred, float), np.asarray(measured, float)
    ok = np.isfinite(pred) & np.isfinite(measured) & (np.abs(pred) > TINY)
    if not ok.any():
        return {"n": 0, "ratio": float("nan"), "relerr": float("nan"), "sign": float("nan")}
    p, m = pred[ok], measured[ok]
    return {"n": int(ok.sum()), "ratio": float(np.median(m / p)),
            "relerr": float(np.median(np.abs(m - p) / np.abs(p))),
            "sign": float(np.mean(np.sign(m) == np.sign(p)))}


def comparison_pairs(rows: pd.DataFrame, q: Quantity, comparison: str) -> tuple[np.ndarray, np.ndarray, str]:
    """(predicted, measured, sample) for one quantity: ``comparison`` "full" or "applied" (see the module
    doc). ``sample`` names the updates used: full, scaled, unshrunk, all, or none (columns missing)."""
    empty = (np.array([]), np.array([]), "none")
    if not has_values(rows, q.pred):
        return empty
    if comparison == "full":
        if not has_values(rows, q.full):
            return empty
        return numeric(rows, q.pred).to_numpy(), numeric(rows, q.full).to_numpy(), "full"
    if comparison != "applied":
        raise BadInputError(f"comparison={comparison!r}; valid: {', '.join(COMPARISONS)}")
    if not has_values(rows, q.actual):
        return empty
    if has_values(rows, "ls_accepted"):
        rows = rows[numeric(rows, "ls_accepted") == 1.0]
    if has_values(rows, "ls_fraction"):
        scale = numeric(rows, "ls_fraction").to_numpy() ** q.power
        return numeric(rows, q.pred).to_numpy() * scale, numeric(rows, q.actual).to_numpy(), "scaled"
    if has_values(rows, "ls_steps"):
        rows = rows[numeric(rows, "ls_steps") == 0]
        return numeric(rows, q.pred).to_numpy(), numeric(rows, q.actual).to_numpy(), "unshrunk"
    return numeric(rows, q.pred).to_numpy(), numeric(rows, q.actual).to_numpy(), "all"


def prediction_table(frame: pd.DataFrame, comparison: str = "full") -> pd.DataFrame:
    """Predicted against measured per (task, variant), for the variants that log a prediction: updates, then
    per quantity <name>_n, <name>_ratio, <name>_relerr (and <name>_sign for reward and cost), and
    <name>_sample (which updates were used). Runs with several constraints add one cost_<key> quantity per
    constraint (predicted against actual change of each cost surrogate, :func:`quantities`)."""
    records = []
    every = quantities(frame)
    for (task, variant), rows in frame.groupby(GROUP, sort=True):
        if not any(has_values(rows, c) for c in PREDICTION_COLUMNS):
            continue
        record: dict[str, object] = {"task": task, "variant": variant, "updates": int(len(rows))}
        for q in every:
            pred, measured, sample = comparison_pairs(rows, q, comparison)
            got = prediction_stats(pred, measured)
            if q.power != 1:
                got.pop("sign")
            record.update({f"{q.name}_{k}": v for k, v in got.items()})
            record[f"{q.name}_sample"] = sample
        records.append(record)
    return pd.DataFrame.from_records(records)


def _share(rows: pd.DataFrame, column: str, test) -> float:
    if not has_values(rows, column):
        return float("nan")
    values = numeric(rows, column).dropna()
    return float(test(values).mean())


def _mean(rows: pd.DataFrame, column: str) -> float:
    return float(numeric(rows, column).mean()) if has_values(rows, column) else float("nan")


def measured_cost_change(frame: pd.DataFrame) -> pd.Series:
    """Per row (update k of a run): ep_cost(k+1) - ep_cost(k), the measured episode-cost change the update
    caused (NaN for a run's last epoch). Indexed like ``frame``."""
    ordered = frame.sort_values(["run", "epoch"])
    cost = numeric(ordered, "ep_cost")
    return (cost.groupby(ordered["run"]).shift(-1) - cost).reindex(frame.index)


def step_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Every algorithm side by side, per (task, variant): kl_mean, kl_max (the KL each update moved);
    ls_shrink_frac (updates with ls_steps > 0), ls_reject_frac (ls_accepted == 0), ls_fraction_mean;
    skipped_frac (updates with a skip_reason: no step applied); cost_change_abs_mean, the mean |measured
    episode-cost change| per update; and, where surr_cost_actual and cost_horizon are logged,
    cost_change_pred_mean (surr_cost_actual x T, the episode-cost change the cost surrogate claims) with its
    Pearson correlation to the measured change (cost_change_corr)."""
    change = measured_cost_change(frame)
    records = []
    for (task, variant), rows in frame.groupby(GROUP, sort=True):
        measured = change.loc[rows.index]
        record = {
            "task": task, "variant": variant, "updates": int(len(rows)), "kl_mean": _mean(rows, "kl"),
            "kl_max": float(numeric(rows, "kl").max()) if has_values(rows, "kl") else float("nan"),
            "ls_shrink_frac": _share(rows, "ls_steps", lambda v: v > 0),
            "ls_reject_frac": _share(rows, "ls_accepted", lambda v: v == 0),
            "ls_fraction_mean": _mean(rows, "ls_fraction"),
            "skipped_frac": (float(rows["skip_reason"].fillna("").astype(str).str.len().gt(0).mean())
                             if "skip_reason" in rows.columns else float("nan")),
            "cost_change_abs_mean": float(measured.abs().mean()),
            "cost_change_pred_mean": float("nan"), "cost_change_corr": float("nan"),
        }
        if has_values(rows, "surr_cost_actual") and has_values(rows, "cost_horizon"):
            claimed = numeric(rows, "surr_cost_actual") * numeric(rows, "cost_horizon")
            record["cost_change_pred_mean"] = float(claimed.mean())
            ok = (claimed.notna() & measured.notna()).to_numpy()
            x, y = claimed.to_numpy()[ok], measured.to_numpy()[ok]
            if ok.sum() >= 3 and np.ptp(x) > 0 and np.ptp(y) > 0:
                record["cost_change_corr"] = float(np.corrcoef(x, y)[0, 1])
        records.append(record)
    return pd.DataFrame.from_records(records)


def share_table(frame: pd.DataFrame, column: str, where: pd.Series | None = None) -> pd.DataFrame:
    """Per (task, variant) that logs the text ``column`` (e.g. ``case``, ``ls_reject``): the share of its
    updates (rows, restricted to ``where`` when given) with each value, one column per value."""
    if column not in frame.columns:
        return pd.DataFrame(columns=GROUP)
    rows = frame if where is None else frame[where]
    rows = rows[rows[column].notna() & (rows[column].astype(str) != "")]
    if rows.empty:
        return pd.DataFrame(columns=GROUP)
    shares = pd.crosstab([rows["task"], rows["variant"]], rows[column].astype(str), normalize="index")
    shares.columns.name = None
    return shares.reset_index()


def case_table(frame: pd.DataFrame) -> pd.DataFrame:
    """The share of updates in each solver case."""
    return share_table(frame, "case")


def reject_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Among updates whose line search shrank or rejected the step, the share of each reason (ls_reject)."""
    if not has_values(frame, "ls_steps"):
        return pd.DataFrame(columns=GROUP)
    return share_table(frame, "ls_reject", numeric(frame, "ls_steps") > 0)


def solved_updates(frame: pd.DataFrame) -> pd.DataFrame:
    """The rows of updates that solved a subproblem, with ``backend``: the logged ``solver_backend`` (the
    one that actually solved, after any fallback), else the grid's solver. An update with no backend and a
    solve time of 0 (TRPO-L's plain step) solved nothing and is left out."""
    rows = frame[numeric(frame, "solve_time").notna()].copy()
    logged = rows["solver_backend"] if "solver_backend" in rows.columns else pd.Series("", index=rows.index)
    logged = logged.fillna("").astype(str)
    rows["backend"] = logged.where(logged != "", rows["solver"].astype(str))
    unsolved = (logged == "") & (numeric(rows, "solve_time") == 0)
    return rows[~unsolved]


def solve_time_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (task, variant, backend) that logs ``solve_time``: updates, mean / median / 90th-percentile solve
    time in milliseconds, and the largest solver_disagreement (NaN unless the runs verified their solver);
    see ``solved_updates`` for which rows count and what ``backend`` is."""
    columns = GROUP + ["backend", "updates", "solve_ms_mean", "solve_ms_median", "solve_ms_p90",
                       "disagreement_max"]
    if not has_values(frame, "solve_time"):
        return pd.DataFrame(columns=columns)
    rows = solved_updates(frame)
    records = []
    for (task, variant, name), group in rows.groupby(GROUP + ["backend"], sort=True):
        ms = numeric(group, "solve_time").to_numpy() * 1e3
        disagreement = (float(numeric(group, "solver_disagreement").max())
                        if "solver_disagreement" in group.columns else float("nan"))
        records.append({"task": task, "variant": variant, "backend": name, "updates": int(ms.size),
                        "solve_ms_mean": float(ms.mean()), "solve_ms_median": float(np.median(ms)),
                        "solve_ms_p90": float(np.percentile(ms, 90)), "disagreement_max": disagreement})
    return pd.DataFrame.from_records(records, columns=columns)


def plot_predictions(frame: pd.DataFrame, out_dir: Path) -> FigureSet:
    """Per task, one scatter per quantity of measured against predicted at the full step (or after the line
    search, scaled, when the full-step values are not logged), one colour per variant, with the line
    measured = predicted."""
    result = FigureSet()
    panels = []
    for q in QUANTITIES:
        if not has_values(frame, q.pred):
            result.notes.append(f"approximation error: no run logs `{q.pred}`; the {q.name} panel is skipped")
            continue
        panels.append((q, "full" if has_values(frame, q.full) else "applied"))
    if not panels:
        return result
    palette = colours(sorted(frame["variant"].unique()))
    for task, task_rows in frame.groupby("task", sort=True):
        if not any(has_values(task_rows, c) for c in PREDICTION_COLUMNS):
            result.notes.append(f"approximation error: no variant on {task} logs predictions")
            continue
        fig, axes = new_figure(1, len(panels), width=4.2, height=4.0)
        for ax, (q, comparison) in zip(axes, panels, strict=True):
            for variant, rows in task_rows.groupby("variant", sort=True):
                pred, measured, _ = comparison_pairs(rows, q, comparison)
                ok = np.isfinite(pred) & np.isfinite(measured)
                if ok.any():
                    ax.scatter(pred[ok], measured[ok], s=14, alpha=0.7, color=palette[variant], label=variant)
            lo = min(ax.get_xlim()[0], ax.get_ylim()[0])
            hi = max(ax.get_xlim()[1], ax.get_ylim()[1])
            ax.plot([lo, hi], [lo, hi], color="black", lw=0.8, ls=":")
            where = "at the full step" if comparison == "full" else "after the line search (scaled)"
            ax.set_xlabel(f"predicted ({q.pred})")
            ax.set_ylabel(f"measured {where}")
            ax.set_title(f"{task}: {q.name}")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        result.files += save_figure(fig, out_dir, f"approx_{task}")
    return result


def plot_steps(frame: pd.DataFrame, out_dir: Path, smooth: int = 1) -> FigureSet:
    """Per task: the KL each update moved over training (every variant that logs ``kl``), the measured
    episode-cost change per update, and the line search's shrink and reject shares (where logged)."""
    result = FigureSet()
    if not has_values(frame, "kl"):
        result.notes.append("step sizes: no run logs `kl`; the KL-per-update figures are skipped")
        return result
    if not has_values(frame, "ls_steps"):
        result.notes.append("line search: no run logs `ls_steps`/`ls_accepted`; the line-search panel is "
                            "skipped")
    palette = colours(sorted(frame["variant"].unique()))
    styles = line_styles(sorted(frame["variant"].unique()))
    with_change = frame.assign(cost_change=measured_cost_change(frame).abs())
    kl_curves = seed_curves(frame, "kl", smooth)
    change_curves = seed_curves(with_change, "cost_change", smooth)
    steps = step_table(frame)
    for task, task_rows in frame.groupby("task", sort=True):
        with_ls = has_values(task_rows, "ls_steps")
        fig, axes = new_figure(1, 3 if with_ls else 2, width=4.6, height=3.8)
        for ax, curves, label in ((axes[0], kl_curves, "mean KL moved per update"),
                                  (axes[1], change_curves, "|episode-cost change| per update")):
            for variant in sorted(task_rows["variant"].unique()):
                curve = curves[(curves["task"] == task) & (curves["variant"] == variant)]
                if len(curve):
                    ax.plot(curve["total_steps"], curve["mean"], color=palette[variant], ls=styles[variant],
                            label=variant)
            ax.set_xlabel("environment steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        if (kl_curves.loc[kl_curves["task"] == task, "mean"] > 0).all():
            axes[0].set_yscale("log")
        axes[0].set_title(f"{task}: KL per update")
        axes[1].set_title(f"{task}: cost change per update")
        axes[0].legend(fontsize=7)
        if with_ls:
            table = steps[(steps["task"] == task) & steps["ls_shrink_frac"].notna()]
            pos = np.arange(len(table))
            axes[2].bar(pos - 0.2, table["ls_shrink_frac"], width=0.4, label="shrunk (ls_steps > 0)")
            axes[2].bar(pos + 0.2, table["ls_reject_frac"], width=0.4, label="rejected (ls_accepted = 0)")
            axes[2].set_xticks(pos, table["variant"], rotation=30, ha="right")
            axes[2].set_ylim(0, 1)
            axes[2].set_ylabel("share of updates")
            axes[2].set_title(f"{task}: line search")
            axes[2].legend(fontsize=7)
        result.files += save_figure(fig, out_dir, f"steps_{task}")
    return result


def plot_solve_time(frame: pd.DataFrame, out_dir: Path) -> FigureSet:
    """Box plot of the per-update solve time (ms, log scale) per variant and backend, pooled over tasks."""
    result = FigureSet()
    if not has_values(frame, "solve_time"):
        result.notes.append("solve time: no run logs `solve_time`; the backend-cost figure is skipped")
        return result
    rows = solved_updates(frame)
    if rows.empty:
        result.notes.append("solve time: no update solved a subproblem; the backend-cost figure is skipped")
        return result
    rows["label"] = rows["variant"] + " [" + rows["backend"] + "]"
    data = {label: numeric(g, "solve_time").to_numpy() * 1e3 for label, g in rows.groupby("label", sort=True)}
    positive = {k: np.clip(v, 1e-6, None) for k, v in data.items()}  # a log axis cannot show 0 ms
    fig, (ax,) = new_figure(1, 1, width=max(4.5, 1.4 * len(data)), height=3.8)
    ax.boxplot(list(positive.values()), tick_labels=list(positive.keys()))
    ax.set_yscale("log")
    ax.set_ylabel("solve time per update (ms)")
    ax.set_title("subproblem solve time by variant [backend]")
    ax.tick_params(axis="x", labelrotation=20)
    ax.grid(alpha=0.3, axis="y")
    result.files += save_figure(fig, out_dir, "solve_time")
    return result
