"""A run killed mid-way resumes from its last checkpoint; progress.csv continues with no lost or duplicated epoch."""

import csv

from cmdp.cli import main
from tests._killed_run import train_until_killed


def epochs_in(path):
    with open(path, newline="") as f:
        return [int(r["epoch"]) for r in csv.DictReader(f)]


def test_killed_run_resumes_without_lost_or_duplicated_epochs(tmp_path):
    out = tmp_path / "run"
    args = ["train", "--algo", "ppo_lag", "--task", "SafetyHopperVelocity-v1", "--total-steps", "8000",
            "--steps-per-epoch", "400", "--update-iters", "2", "--checkpoint-every", "2", "--out", str(out),
            "--no-tensorboard", "--no-progress-bar"]
    progress = out / "progress.csv"
    before = train_until_killed(args, progress)
    assert 5 <= len(before) < 20, "the run should have been killed mid-way"

    assert main([*args, "--resume"]) == 0
    after = epochs_in(progress)
    assert after == list(range(1, 21))
