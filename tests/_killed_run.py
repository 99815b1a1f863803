"""Run a training command in a child process and kill it mid-way: the set-up of the resume tests."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def train_until_killed(args: list[str], progress: Path, epochs: int = 5, timeout_s: float = 120.0) -> list[int]:
    """Start ``cmdp <args>`` in its own process group, SIGKILL it once ``progress`` (its progress.csv) holds
    ``epochs`` rows (or after ``timeout_s``), and return the epochs written before the kill: the set-up of the
    resume-after-a-crash tests. The child gets this process's sys.path, so a worktree's code is the one run."""

    def written() -> list[int]:
        with open(progress, newline="") as f:
            return [int(r["epoch"]) for r in csv.DictReader(f)]

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-m", "cmdp", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if progress.exists() and len(written()) >= epochs:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return written()
