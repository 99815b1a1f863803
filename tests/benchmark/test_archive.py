"""A grid carried across sessions through ``cmdp.benchmark.archive``: a real tiny grid's run, killed part-way,
saved, restored into an empty directory and continued resumes from the archived checkpoint (a resume restarts
the episodes, so the epochs after the checkpoint are redone, not reproduced bit for bit)."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

from cmdp.benchmark import archive
from cmdp.cli import main

TASK = "TinyCMDP-v0"
BASE = ["--algos", "ppo_lag", "--tasks", TASK, "--seeds", "0", "--workers", "1",
        "--set", "steps_per_epoch=500", "--set", "update_iters=2", "--set", "checkpoint_every=2",
        "--set", "cost_limit=1.5"]
RUN = f"ppo_lag-{TASK}-none-seed0"


def computed_columns(run_dir: Path) -> list[dict[str, str]]:
    """progress.csv without the wall-clock columns (the only ones two identical runs may differ in)."""
    with (run_dir / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in row.items() if "time" not in k and k != "steps_per_s"} for row in rows]


def checkpoints(run_dir: Path) -> list[str]:
    folder = run_dir / "checkpoints"
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("straight")
    assert main(["benchmark", *BASE, "--total-steps", "3000", "--out", str(out)]) == 0
    return out / "runs" / RUN


def test_a_grid_saved_restored_and_continued_matches_one_run_in_one_go(straight, tmp_path):
    """Catches: an archive that loses the checkpoint a run resumes from (the continued run would start over
    and differ), keeps progress rows past the checkpoint (the resumed log would repeat epochs), or lets the
    runner skip a run that is not finished."""
    first, store, second = tmp_path / "first", tmp_path / "archive", tmp_path / "second"
    # a run killed after logging epoch 3 of 6 (checkpoints every 2 epochs): the straight run's directory
    # without its finished marker, its checkpoints after epoch 2 and its progress rows after epoch 3
    killed = first / "runs" / RUN
    shutil.copytree(straight, killed)
    (killed / "DONE.json").unlink()
    for epoch in (4, 6):
        (killed / "checkpoints" / f"epoch_{epoch:06d}.pt").unlink()
    with (killed / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    rows = rows[:3]
    rows[0]["ep_return"] = "-777"  # a sentinel: a run that started over instead of resuming recomputes it
    with (killed / "progress.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    report = archive.save(first, store)
    assert report.copied == [RUN] and report.finished == []
    assert checkpoints(store / "runs" / RUN) == ["epoch_000002.pt"]
    assert archive.progress_epochs(store / "runs" / RUN) == 3

    assert archive.restore(store, second).copied == [RUN]
    assert main(["benchmark", *BASE, "--total-steps", "3000", "--out", str(second)]) == 0
    continued, original = computed_columns(second / "runs" / RUN), computed_columns(straight)
    assert [row["epoch"] for row in continued] == [str(k) for k in range(1, 7)]
    assert continued[0]["ep_return"] == "-777"  # kept: the run resumed after epoch 2
    assert continued[1] == original[1]
    assert continued[5]["total_steps"] == "3000"

    # a finished run is archived without checkpoints, and the runner then skips it
    report = archive.save(second, store)
    assert report.copied == [RUN] and report.finished == [RUN]
    assert checkpoints(store / "runs" / RUN) == []
    assert json.loads((store / "runs" / RUN / "DONE.json").read_text())["epochs"] == 6
    third = tmp_path / "third"
    archive.restore(store, third)
    assert main(["benchmark", *BASE, "--total-steps", "3000", "--out", str(third)]) == 0
    with (third / "summary.csv").open(newline="") as f:
        assert [row["status"] for row in csv.DictReader(f)] == ["skipped"]


def test_restore_never_replaces_a_run_that_is_further_along(straight, tmp_path):
    """Catches: a restore that overwrites newer local work with an older archive."""
    store, local = tmp_path / "archive", tmp_path / "local"
    old = store / "runs" / RUN
    old.mkdir(parents=True)
    for name in ("config.json", "cell.json"):
        (old / name).write_text((straight / name).read_text())
    lines = (straight / "progress.csv").read_text().splitlines()
    (old / "progress.csv").write_text("\n".join(lines[:3]) + "\n")  # 2 epochs, not finished
    archive.save(straight.parent.parent, local)  # the finished run
    report = archive.restore(store, local)
    assert report.copied == [] and report.unchanged == [RUN]
    assert archive.progress_epochs(local / "runs" / RUN) == 6


def test_a_folder_without_runs_is_refused_with_exit_2(tmp_path, capsys):
    assert archive.main(["save", str(tmp_path), str(tmp_path / "a")]) == 2
    assert "no runs/ folder" in capsys.readouterr().err


def _grid_of_a_finished_and_an_unfinished_run(straight: Path, grid: Path) -> tuple[Path, Path]:
    """GRID/runs/ holding a copy of the finished run (with its checkpoints, as a grid directory keeps them) and a
    copy of it killed after epoch 3 (no DONE.json, checkpoints up to epoch 2, 3 progress rows)."""
    finished, killed = grid / "runs" / RUN, grid / "runs" / f"{RUN}-killed"
    shutil.copytree(straight, finished)
    shutil.copytree(straight, killed)
    (killed / "DONE.json").unlink()
    for epoch in (4, 6):
        (killed / "checkpoints" / f"epoch_{epoch:06d}.pt").unlink()
    lines = (straight / "progress.csv").read_text().splitlines()
    (killed / "progress.csv").write_text("\n".join(lines[:4]) + "\n")
    return finished, killed


def _mtimes(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


def test_saving_an_unchanged_grid_again_copies_nothing_and_rewrites_no_file(straight, tmp_path):
    """Catches a save that re-copies a finished run every time (its archived copy keeps no checkpoint, so a
    newer-than test on the checkpoint epoch always finds the grid's copy newer) and reports it as copied, or
    that rewrites an unfinished run already archived at its latest checkpoint. The archived files' mtimes are
    set to an old time after the first save: a rewrite (shutil.copy2 carries the source's mtime) would show."""
    grid, store = tmp_path / "grid", tmp_path / "archive"
    _grid_of_a_finished_and_an_unfinished_run(straight, grid)
    first = archive.save(grid, store)
    assert sorted(first.copied) == [RUN, f"{RUN}-killed"] and first.finished == [RUN]
    assert checkpoints(store / "runs" / f"{RUN}-killed") == ["epoch_000002.pt"]
    assert checkpoints(store / "runs" / RUN) == []
    old = 1_000_000_000
    for path in (store / "runs").rglob("*"):
        if path.is_file():
            os.utime(path, ns=(old, old))
    before = _mtimes(store)
    second = archive.save(grid, store)
    assert second.copied == [] and sorted(second.unchanged) == [RUN, f"{RUN}-killed"]
    assert second.finished == [RUN]
    assert _mtimes(store) == before and set(before.values()) == {old}


def test_a_finished_run_whose_progress_changed_is_saved_again(straight, tmp_path):
    """Catches a save that leaves an archived finished run alone although the grid's copy has a different
    progress.csv (the run done again, same epochs) or more epochs (a longer budget continued it), while the
    unchanged unfinished run beside it is still left alone."""
    grid, store = tmp_path / "grid", tmp_path / "archive"
    finished, _ = _grid_of_a_finished_and_an_unfinished_run(straight, grid)
    archive.save(grid, store)
    text = (finished / "progress.csv").read_text()
    with (finished / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    rows[-1]["ep_return"] = "-777"  # the same 6 epochs, other values
    with (finished / "progress.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    assert (finished / "progress.csv").read_text() != text
    report = archive.save(grid, store)
    assert report.copied == [RUN] and report.unchanged == [f"{RUN}-killed"]
    assert (store / "runs" / RUN / "progress.csv").read_text() == (finished / "progress.csv").read_text()
    assert checkpoints(store / "runs" / RUN) == []

    with (finished / "progress.csv").open("a", newline="") as f:  # a 7th epoch: the grid's copy is further on
        csv.DictWriter(f, fieldnames=list(rows[0])).writerow({**rows[-1], "epoch": "7"})
    assert archive.save(grid, store).copied == [RUN]
    assert archive.progress_epochs(store / "runs" / RUN) == 7
    # a restore never replaces a local finished run as far along, even one with other values
    local = (finished / "progress.csv").read_text()
    (store / "runs" / RUN / "progress.csv").write_text(local.replace("-777", "-555"))
    assert archive.restore(store, grid).unchanged == [RUN, f"{RUN}-killed"]
    assert (finished / "progress.csv").read_text() == local
