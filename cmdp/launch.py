"""Multi-process runs: ``cmdp train ... --nproc N`` starts itself again under torchrun.

Three ways to run the same training on several processes (gloo on CPU; NCCL for CUDA tensors where GPUs
exist); each process samples its own envs with its own seeds and the ranks keep identical models:

    cmdp train --algo ppo_lag --task SafetyHopperVelocity-v1 --nproc 4          # this machine, 4 processes
    torchrun --nproc-per-node 4 -m cmdp train --algo ppo_lag ...                # the same, by hand
    torchrun --nnodes 2 --nproc-per-node 8 --rdzv-backend c10d \\
        --rdzv-endpoint HOST:29400 --rdzv-id RUN -m cmdp train --algo ppo_lag ...  # on each of 2 machines

``--nproc N`` runs ``python -m torch.distributed.run --nproc-per-node N --standalone -m cmdp train ARGS``
(ARGS without ``--nproc``). Every collective waits at most ``--dist-timeout`` seconds, so a rank that dies or
hangs stops the run with a message; rank 0 alone writes progress.csv and checkpoints (atomically, so the
last one is intact) and ``--resume`` continues a distributed run like any other.

``--dist-update`` says how the ranks share the update (:func:`cmdp.distributed.shared_update`): ``learner``
(default: every rank samples, rank 0 updates on all the samples and sends the result back; what pays for
small networks on CPUs) or ``allreduce`` (every rank updates on its own samples, one gradient all-reduce per
minibatch). docs/speed.md ("Ranks") measures both and says which scales.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from cmdp.checkpoint import latest_checkpoint


def strip_flag(argv: list[str], flag: str) -> list[str]:
    """``argv`` without ``flag VALUE`` / ``flag=VALUE`` (every occurrence)."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == flag:
            skip = True
        elif not arg.startswith(flag + "="):
            out.append(arg)
    return out


def torchrun_command(argv: list[str], nproc: int) -> list[str]:
    """The command that runs ``cmdp ARGV`` (``argv`` starts with the subcommand, ``--nproc`` removed) as
    ``nproc`` processes on this machine."""
    return [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(nproc), "--standalone",
            "-m", "cmdp", *strip_flag(argv, "--nproc")]


def run_under_torchrun(argv: list[str], nproc: int, run_dir: Path) -> int:
    """Run ``cmdp ARGV`` on ``nproc`` local processes and wait; returns 0, or 1 after saying what failed."""
    returncode = subprocess.run(torchrun_command(argv, nproc), check=False).returncode
    if returncode == 0:
        return 0
    last = latest_checkpoint(run_dir)
    kept = (f"its last checkpoint, epoch {last[0]} ({last[1]}), is intact: continue it with "
            f"`cmdp train --resume --out {run_dir} --nproc {nproc}`" if last else "it wrote no checkpoint")
    print(f"cmdp train: failed: the {nproc}-process run stopped (torchrun exit code {returncode}): a process "
          f"died or raised an error (its message is above); {kept}", file=sys.stderr)
    return 1
