"""A grid that spans several sessions or machines: keep its state in a small folder that can be committed.

A grid run with ``cmdp benchmark`` writes every checkpoint of every run (about 200 kB each for [64, 64]
networks, one per ``checkpoint_every`` epochs). To carry a partly run grid from one machine or session to the
next, ``save`` copies what the runner needs and the analysis reads into an archive folder:

    ARCHIVE/runs/<cell>/config.json, cell.json, progress.csv     every run
    ARCHIVE/runs/<cell>/DONE.json                                a finished run (the runner then skips it)
    ARCHIVE/runs/<cell>/checkpoints/epoch_<k>.pt                 only an unfinished run's latest checkpoint
    ARCHIVE/runs/<cell>/error.txt                                a failed run's traceback

``restore`` copies an archive back into a grid directory, run by run, where the archive holds more epochs
than the grid directory (a newer local run is never replaced). Then the same ``cmdp benchmark`` command goes
on: finished cells are skipped and unfinished ones resume from the archived checkpoint, redoing at most the
epochs after it (the logger drops progress.csv rows past the checkpoint). ``cmdp report ARCHIVE`` reads the
archive as it reads a grid directory.

    python -m cmdp.benchmark.archive save runs/paper-findings docs/results/paper-findings
    python -m cmdp.benchmark.archive restore docs/results/paper-findings runs/paper-findings
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from cmdp.checkpoint import list_checkpoints
from cmdp.errors import BadInputError
from cmdp.run_files import (
    CELL_FILE,
    CHECKPOINTS_FOLDER,
    DONE_MARKER,
    ERROR_FILE,
    PROGRESS_FILE,
    RUN_CONFIG_FILE,
    RUNS_FOLDER,
)

RUN_FILES = (RUN_CONFIG_FILE, CELL_FILE, PROGRESS_FILE, DONE_MARKER, ERROR_FILE)


@dataclass
class ArchiveReport:
    """What ``save`` or ``restore`` did, run names by outcome."""

    copied: list[str] = field(default_factory=list)  # runs whose files were written
    unchanged: list[str] = field(default_factory=list)  # runs already up to date at the destination
    finished: list[str] = field(default_factory=list)  # of the copied and unchanged, those with DONE.json


def progress_epochs(run_dir: Path) -> int:
    """Rows of RUN_DIR/progress.csv (0 when there is none): the epochs the run has logged."""
    path = run_dir / PROGRESS_FILE
    if not path.exists():
        return 0
    with open(path, newline="") as f:
        return max(sum(1 for _ in csv.reader(f)) - 1, 0)


def _state(run_dir: Path) -> tuple[bool, int, int]:
    """(finished, an unfinished run's latest checkpoint epoch or 0, logged epochs): the order in which one copy
    is newer. A finished run's checkpoints do not count: its archived copy keeps none."""
    finished = (run_dir / DONE_MARKER).exists()
    found = [] if finished else list_checkpoints(run_dir)
    return finished, found[-1][0] if found else 0, progress_epochs(run_dir)


def _same_file(a: Path, b: Path) -> bool:
    """Both missing, or both there with the same bytes."""
    if not a.exists() or not b.exists():
        return a.exists() == b.exists()
    return a.stat().st_size == b.stat().st_size and a.read_bytes() == b.read_bytes()


def _up_to_date(src: Path, dest: Path, saving: bool) -> bool:
    """Whether ``dest`` needs no copy of the run ``src``: it is further along, or as far along and, when saving
    a finished run, holds the same DONE.json and progress.csv (a finished run run again with the same epochs
    replaces its archived copy; a restore never replaces a local run as far along)."""
    if not dest.exists():
        return False
    src_state, dest_state = _state(src), _state(dest)
    if dest_state != src_state:
        return dest_state > src_state
    if saving and src_state[0]:
        return all(_same_file(src / name, dest / name) for name in (DONE_MARKER, PROGRESS_FILE))
    return True


def _copy_run(src: Path, dest: Path, latest_checkpoint_only: bool) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:
        if (src / name).exists():
            shutil.copy2(src / name, dest / name)
        else:
            (dest / name).unlink(missing_ok=True)
    found = list_checkpoints(src)
    if latest_checkpoint_only:  # a finished run needs none to be skipped, an unfinished one its latest to resume
        found = [] if (src / DONE_MARKER).exists() else found[-1:]
    folder = dest / CHECKPOINTS_FOLDER
    for _, old in list_checkpoints(dest):
        if old.name not in {p.name for _, p in found}:
            old.unlink()
    for _, path in found:
        folder.mkdir(exist_ok=True)
        if not (folder / path.name).exists():
            shutil.copy2(path, folder / path.name)
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()


def _runs(grid_dir: Path) -> list[Path]:
    folder = Path(grid_dir) / RUNS_FOLDER
    if not folder.is_dir():
        raise BadInputError(f"{grid_dir} holds no {RUNS_FOLDER}/ folder: not a benchmark grid or archive")
    return sorted(p for p in folder.iterdir() if p.is_dir() and (p / RUN_CONFIG_FILE).exists())


def _transfer(src_grid: Path, dest_grid: Path, saving: bool) -> ArchiveReport:
    """Copy the runs of ``src_grid`` that ``dest_grid`` lacks or holds an older copy of (``saving``: into an
    archive, which keeps an unfinished run's latest checkpoint only and a finished run's none)."""
    report = ArchiveReport()
    for src in _runs(src_grid):
        dest = Path(dest_grid) / RUNS_FOLDER / src.name
        if _up_to_date(src, dest, saving):
            report.unchanged.append(src.name)
        else:
            _copy_run(src, dest, latest_checkpoint_only=saving)
            report.copied.append(src.name)
        if (src / DONE_MARKER).exists():
            report.finished.append(src.name)
    return report


def save(grid_dir: Path, archive_dir: Path) -> ArchiveReport:
    """Copy every run of ``grid_dir`` into ``archive_dir`` that is newer there: its small files, and for an
    unfinished run its latest checkpoint only (older archived checkpoints are removed); a finished run keeps
    no checkpoint. A finished run archived with the same DONE.json and progress.csv, or an unfinished one with
    the same latest checkpoint and logged epochs, is left alone (its files not rewritten). Returns what was
    copied."""
    return _transfer(Path(grid_dir), Path(archive_dir), saving=True)


def restore(archive_dir: Path, grid_dir: Path) -> ArchiveReport:
    """Copy every archived run into ``grid_dir`` where the archive is ahead (finished, a later checkpoint or
    more logged epochs); a run that is as far or further along in ``grid_dir`` is left alone."""
    return _transfer(Path(archive_dir), Path(grid_dir), saving=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cmdp.benchmark.archive", description=__doc__.split("\n")[0])
    parser.add_argument("action", choices=("save", "restore"),
                        help="save GRID_DIR ARCHIVE_DIR, or restore ARCHIVE_DIR GRID_DIR")
    parser.add_argument("source", type=Path, help="where the runs are read from")
    parser.add_argument("destination", type=Path, help="where they are written")
    args = parser.parse_args(argv)
    try:
        report = (save if args.action == "save" else restore)(args.source, args.destination)
    except BadInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{args.action}: {len(report.copied)} runs copied, {len(report.unchanged)} already up to date, "
          f"{len(report.finished)} finished")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
