"""``cmdp train --algo ALGO --task TASK [...]``: every TrainConfig field and the algorithm's own settings
are flags; ``--config FILE`` (JSON/TOML) supplies any of them; explicit flags win. ``--resume`` continues the
run in ``--out`` from its latest checkpoint, with its saved config as the base.

``--nproc N`` runs the same training on N torch.distributed processes (see :mod:`cmdp.launch`; plain
``torchrun ... -m cmdp train`` works too). How many processes ran a run is not part of its config: the
total steps per epoch, and so config.json's meaning, are the same for any N."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from cmdp import distributed
from cmdp.algorithms import ALGORITHMS, algorithm_class, check_configs, solver_algorithms, solver_settings_error
from cmdp.commands import add_trust_checkpoint_flag
from cmdp.config import SOLVER_SETTINGS, TrainConfig, add_dataclass_flags, build, load_config_file, split_config
from cmdp.distributed import DEFAULT_TIMEOUT_S
from cmdp.errors import BadInputError, choice_error
from cmdp.run_files import RUN_CONFIG_FILE


def _peek(argv: list[str], flag: str) -> str | None:
    for i, arg in enumerate(argv):
        if arg == flag and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith(flag + "="):
            return arg.split("=", 1)[1]
    return None


def _algo_name(argv: list[str]) -> str:
    name = _peek(argv, "--algo")
    if name is None:
        config = _peek(argv, "--config")
        name = load_config_file(config).get("algo") if config else None
    if name is None and "--resume" in argv and (out := _peek(argv, "--out")):
        saved = Path(out) / RUN_CONFIG_FILE
        name = json.loads(saved.read_text()).get("algo") if saved.exists() else None
    name = name or TrainConfig.algo
    if name not in ALGORITHMS:
        raise choice_error("algorithm", name, list(ALGORITHMS))
    return name


_NOT_CONFIG = ("command", "config", "resume", "trust_checkpoint", "debug", "nproc", "dist_timeout")  # how, not what


def add_arguments(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="JSON or TOML file of settings, algorithm settings under algo_config (flags override it)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint, with its saved config as the base")
    add_trust_checkpoint_flag(parser, "with --resume: ")
    parser.add_argument("--nproc", type=int, default=1,
                        help="run on this many torch.distributed processes on this machine (default: 1)")
    parser.add_argument("--dist-timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="SECONDS",
                        help="seconds a process waits for the others in a collective before the run stops "
                             f"(default: {DEFAULT_TIMEOUT_S:g})")
    parser.set_defaults(_argv=list(argv))
    algo = _algo_name(argv)
    cls = algorithm_class(algo)
    solver_algos = ", ".join(solver_algorithms())
    names = [f for f in TrainConfig.__dataclass_fields__ if f not in SOLVER_SETTINGS]
    add_dataclass_flags(parser, TrainConfig, only=tuple(names), title="run settings (TrainConfig)",
                        choices={"algo": list(ALGORITHMS)})
    add_dataclass_flags(parser, TrainConfig, only=SOLVER_SETTINGS, title="solver settings (TrainConfig)",
                        description=f"only for the algorithms that solve a convex subproblem: {solver_algos}"
                        + ("" if cls.uses_solver else f"; {algo} refuses them"),
                        # for the others any value is refused as not applying, not as an unknown backend
                        choices=None if cls.uses_solver else dict.fromkeys(SOLVER_SETTINGS))
    given = _peek(argv, "--algo") is not None
    add_dataclass_flags(parser, cls.Config, title=f"{algo} settings ({cls.Config.__name__})",
                        description="this group follows --algo" + ("" if given else f" (here the default, {algo})")
                        + "; `cmdp train --algo NAME --help` lists another algorithm's settings")
    parser.set_defaults(_algo=algo, _algo_config_cls=cls.Config)


def configs_from_args(args: argparse.Namespace) -> tuple[TrainConfig, object]:
    given = {k: v for k, v in vars(args).items() if not k.startswith("_") and k not in _NOT_CONFIG}
    train_names = set(TrainConfig.__dataclass_fields__)
    cli_train = {k: v for k, v in given.items() if k in train_names}
    cli_algo = {k: v for k, v in given.items() if k not in train_names}
    solver_flags = [name for name in SOLVER_SETTINGS if name in cli_train]
    if solver_flags and not algorithm_class(args._algo).uses_solver:  # even a flag repeating the default
        raise solver_settings_error(args._algo, solver_flags)
    file_train, file_algo = split_config(load_config_file(args.config)) if args.config else ({}, {})
    saved_train: dict[str, Any] = {}
    saved_algo: dict[str, Any] = {}
    if args.resume:
        out = cli_train.get("out") or file_train.get("out")
        if not out:
            raise BadInputError("--resume needs --out RUN_DIR (the run to continue)")
        saved = Path(out) / RUN_CONFIG_FILE
        if saved.exists():
            saved_train, saved_algo = split_config(json.loads(saved.read_text()))
    train = build(TrainConfig, saved_train, file_train, cli_train)
    algo = build(args._algo_config_cls, saved_algo, file_algo, cli_algo)
    return train, algo


def run(args: argparse.Namespace) -> int:
    from cmdp.launch import run_under_torchrun
    from cmdp.trainer import plan_epochs, train

    if args.nproc < 1:
        raise BadInputError(f"bad value for --nproc: {args.nproc}; valid: a positive number of processes")
    if not args.dist_timeout > 0:
        raise BadInputError(f"bad value for --dist-timeout: {args.dist_timeout}; valid: seconds > 0")
    train_cfg, algo_cfg = configs_from_args(args)
    if distributed.launched_by_torchrun():
        launched = int(os.environ["WORLD_SIZE"])
        if args.nproc not in (1, launched):
            raise BadInputError(f"bad value for --nproc: {args.nproc}; valid: 1 or {launched} under "
                                f"torchrun, which already started {launched} processes")
    elif args.nproc > 1:  # refuse bad input here, before starting the processes
        check_configs(train_cfg, algo_cfg)
        plan_epochs(train_cfg, world_size=args.nproc, rank=0)
        return run_under_torchrun(args._argv, args.nproc, train_cfg.run_dir())
    distributed.init_from_env(args.dist_timeout)
    try:
        train(train_cfg, algo_cfg, resume=args.resume, trust_checkpoint=args.trust_checkpoint)
    finally:
        distributed.shutdown()
    return 0
