"""Runs with several constraints in the analysis: the report draws one cost panel per key with its limit, and
the approximation-error table compares predicted and measured change per constraint (real CPO runs)."""

import json

import numpy as np
import pytest

from analysis.approx_error import prediction_table
from analysis.report import ReportSettings, write_report
from analysis.results import load_results
from cmdp.cli import main

FLAGS = ["--steps-per-epoch", "400", "--total-steps", "1600", "--num-envs", "2", "--critic-iters", "1",
         "--no-tensorboard", "--no-progress-bar", "--cost-keys", "cost_a,cost_b", "--cost-limit", "1.5,1"]


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("grid")
    for seed in (0, 1):
        run = out / "runs" / f"cpo-TwoCostFork-v0-clarabel-seed{seed}"
        assert main(["train", "--algo", "cpo", "--task", "TwoCostFork-v0", "--seed", str(seed),
                     "--out", str(run), *FLAGS]) == 0
    return out


def test_limits_per_key_and_their_sum(grid):
    """Catches a list-valued cost_limit breaking the results table, or the per-key limits getting lost."""
    frame = load_results(grid)
    assert set(frame["cost_limit"].astype(float)) == {2.5}  # the sum, against ep_cost (the summed cost)
    assert set(frame["cost_limit_cost_a"]) == {1.5} and set(frame["cost_limit_cost_b"]) == {1.0}
    saved = json.loads((grid / "runs" / "cpo-TwoCostFork-v0-clarabel-seed0" / "config.json").read_text())
    assert saved["cost_limit"] == [1.5, 1.0] and saved["cost_keys"] == "cost_a,cost_b"


def test_approximation_error_per_constraint(grid):
    """Catches the approximation-error study ignoring all but the summed cost: one cost_<key> quantity per
    constraint, with pairs counted and a ratio of actual to predicted change near 1 for the linear model at
    the full step (tiny tabular network, steps of KL 0.01)."""
    table = prediction_table(load_results(grid), "full")
    for key in ("cost_a", "cost_b"):
        assert table[f"cost_{key}_n"].iloc[0] > 0
        assert np.isfinite(table[f"cost_{key}_relerr"].iloc[0])
        assert 0.5 < table[f"cost_{key}_ratio"].iloc[0] < 1.5


def test_report_draws_a_cost_panel_per_key(grid):
    """Catches cmdp report drawing only the summed cost for a run with several constraints."""
    report = write_report(grid, settings=ReportSettings(last_n=2))
    figures = {p.name for p in (report.parent).rglob("*.png")}
    assert "curves_TwoCostFork-v0_costs.png" in figures, sorted(figures)
    header = (report.parent / "tables" / "approximation_full.csv").read_text().splitlines()[0]
    assert "cost_cost_a_ratio" in header and "cost_cost_b_ratio" in header
