"""``cmdp render [RUN_DIR] [--task TASK] --out FILE.gif``: a short video of a policy (random if no run);
a multi-agent run shows its team policy on its PettingZoo task (docs/multi_agent.md)."""

from __future__ import annotations

import argparse
import os

from cmdp.commands import add_trust_checkpoint_flag
from cmdp.config import parse_int


def add_arguments(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    parser.add_argument("run_dir", nargs="?", default=None, metavar="RUN_DIR",
                        help="a run directory written by cmdp train; without it, random actions on --task")
    parser.add_argument("--task", default=None, help="task to show (default: the run's task)")
    parser.add_argument("--out", default="policy.gif", metavar="FILE",
                        help="video to write, .gif or .mp4 (default: policy.gif)")
    parser.add_argument("--steps", type=parse_int, default=300,
                        help="environment steps to record; episodes restart when they end (default: 300)")
    parser.add_argument("--seed", type=parse_int, default=0, help="seed of the environment reset (default: 0)")
    add_trust_checkpoint_flag(parser)


def run(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (osmesa also works)
    from cmdp.evaluate import record

    path = record(args.out, args.run_dir, args.task, args.steps, args.seed, trust_checkpoint=args.trust_checkpoint)
    print(f"wrote {path}")
    return 0
