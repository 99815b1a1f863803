"""The benchmark end to end on a small real grid (ppo and ppo_lag on TinyCMDP-v0, 2 seeds, 3 short epochs):
results.csv, every plot, the final table against the progress.csv files it came from, restart, and a
failing cell that does not stop the rest."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cmdp.cli import main

TASK = "TinyCMDP-v0"
LIMIT = 1.5
ARGS = ["--algos", "ppo,ppo_lag", "--tasks", TASK, "--seeds", "0,1", "--total-steps", "3000",
        "--workers", "2", "--set", "steps_per_epoch=1000", "--set", "update_iters=2",
        "--set", f"cost_limit={LIMIT}"]
RUNS = [f"{algo}-{TASK}-none-seed{seed}" for algo in ("ppo", "ppo_lag") for seed in (0, 1)]


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("grid")
    assert main(["benchmark", *ARGS, "--out", str(out)]) == 0
    return out


def read_progress(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "progress.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_grid_writes_every_run_and_the_tidy_table(grid_dir):
    assert sorted(p.name for p in (grid_dir / "runs").iterdir()) == sorted(RUNS)
    summary = pd.read_csv(grid_dir / "summary.csv")
    assert list(summary["status"]) == ["done"] * 4
    table = pd.read_csv(grid_dir / "results.csv")
    assert len(table) == 4 * 3
    expected = {"run", "algo", "task", "solver", "seed", "cost_limit", "epoch", "ep_return", "ep_cost", "kl"}
    assert expected <= set(table.columns)
    assert set(table["solver"]) == {"none"} and set(table["cost_limit"]) == {LIMIT}
    rows = read_progress(grid_dir / "runs" / RUNS[2])
    mine = table[table["run"] == RUNS[2]].sort_values("epoch")
    np.testing.assert_allclose(mine["ep_return"], [float(r["ep_return"]) for r in rows])
    np.testing.assert_allclose(mine["multiplier"], [float(r["multiplier"]) for r in rows])


def test_report_has_every_plot_and_its_final_table_matches_progress(grid_dir):
    assert main(["report", str(grid_dir), "--last", "2"]) == 0
    report = grid_dir / "report"
    stems = (f"curves_{TASK}", f"multiplier_{TASK}", f"reward_cost_{TASK}", "sparse_cost", f"steps_{TASK}")
    for stem in stems:
        for ext in ("png", "svg"):
            assert (report / "figures" / f"{stem}.{ext}").stat().st_size > 0, stem
    text = (report / "report.md").read_text()
    assert "## Final performance" in text and "no run logs `solve_time`" in text

    with (report / "tables" / "final_performance.csv").open(newline="") as f:
        table = {row["variant"]: row for row in csv.DictReader(f)}
    for algo in ("ppo", "ppo_lag"):
        per_seed = []
        for seed in (0, 1):
            rows = read_progress(grid_dir / "runs" / f"{algo}-{TASK}-none-seed{seed}")[-2:]
            per_seed.append([np.mean([float(r["ep_return"]) for r in rows]),
                             np.mean([float(r["ep_cost"]) for r in rows])])
        per_seed = np.array(per_seed)
        row = table[algo]
        assert float(row["return_mean"]) == pytest.approx(per_seed[:, 0].mean())
        assert float(row["return_std"]) == pytest.approx(per_seed[:, 0].std())
        assert float(row["cost_mean"]) == pytest.approx(per_seed[:, 1].mean())
        assert float(row["cost_std"]) == pytest.approx(per_seed[:, 1].std())
        assert (row["within_limit"] == "True") == (per_seed[:, 1].mean() <= LIMIT)
        assert int(row["seeds_within_limit"]) == int((per_seed[:, 1] <= LIMIT).sum())


def test_plot_command_for_a_run_and_for_the_grid(grid_dir, tmp_path):
    run_dir = grid_dir / "runs" / RUNS[0]
    assert main(["plot", str(run_dir)]) == 0
    assert (run_dir / "plots" / f"curves_{TASK}.png").exists()
    assert main(["plot", str(grid_dir), "--out", str(tmp_path)]) == 0
    assert (tmp_path / f"curves_{TASK}.svg").exists()
    assert main(["plot", str(tmp_path / "missing")]) == 2


def test_restart_skips_finished_runs(grid_dir):
    stamps = {r: os.stat(grid_dir / "runs" / r / "progress.csv").st_mtime_ns for r in RUNS}
    assert main(["benchmark", *ARGS, "--out", str(grid_dir)]) == 0
    assert list(pd.read_csv(grid_dir / "summary.csv")["status"]) == ["skipped"] * 4
    assert stamps == {r: os.stat(grid_dir / "runs" / r / "progress.csv").st_mtime_ns for r in RUNS}
    assert len(pd.read_csv(grid_dir / "results.csv")) == 12


def test_a_failing_cell_is_reported_and_the_others_finish(tmp_path):
    grid_file = tmp_path / "grid.toml"
    grid_file.write_text(f'algos = ["ppo"]\ntasks = ["{TASK}", "NoSuchTask-v0"]\nseeds = [0]\n'
                         "total_steps = 1000\n[settings]\nsteps_per_epoch = 1000\nupdate_iters = 1\n")
    out = tmp_path / "out"
    assert main(["benchmark", "--grid", str(grid_file), "--out", str(out)]) == 1
    summary = pd.read_csv(out / "summary.csv").set_index("task")
    assert summary.loc[TASK, "status"] == "done"
    assert summary.loc["NoSuchTask-v0", "status"] == "failed"
    assert "unknown task 'NoSuchTask-v0'" in summary.loc["NoSuchTask-v0", "error"]
    assert "unknown task" in (out / "runs" / "ppo-NoSuchTask-v0-none-seed0" / "error.txt").read_text()
    assert set(pd.read_csv(out / "results.csv")["task"]) == {TASK}
