"""The safety layer of a run: fitted before training and saved with the run, reloaded by eval and render.

    RUN_DIR/safety_layer.pt         the constraint model (spec + tensors; read with weights_only=True)
    RUN_DIR/safety_layer_fit.json   its held-out fit error (also printed when training starts)
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from cmdp.checkpoint import load_checkpoint, plain_state
from cmdp.errors import BadInputError
from cmdp.run_files import SAFETY_FIT_FILE, SAFETY_LAYER_FILE
from cmdp.safety_layer.model import ConstraintModel
from cmdp.safety_layer.pretrain import FitReport, collect_transitions, fit_constraint_model
from cmdp.safety_layer.wrapper import SafetyLayer

Wrapper = Callable[[gym.Env], gym.Env]


def pretrain(task: str, steps: int, epochs: int, hidden: tuple[int, ...], seed: int) -> tuple[ConstraintModel,
                                                                                                 FitReport]:
    """Collect ``steps`` random-action transitions on a fresh ``task`` env and fit the constraint models."""
    env = gym.make(task)
    try:
        data = collect_transitions(env, steps, seed)
    finally:
        env.close()
    return fit_constraint_model(data, hidden, epochs, seed)


def save_model(run_dir: Path, model: ConstraintModel, report: FitReport) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.save(plain_state({"spec": model.spec(), "state": model.state_dict(),
                            "fit": dataclasses.asdict(report)}), run_dir / SAFETY_LAYER_FILE)
    (run_dir / SAFETY_FIT_FILE).write_text(json.dumps(dataclasses.asdict(report), indent=2) + "\n")


def load_model(run_dir: Path) -> ConstraintModel:
    """The constraint model a run saved (read without running code from the file)."""
    path = Path(run_dir) / SAFETY_LAYER_FILE
    if not path.exists():
        raise BadInputError(f"the run in {str(run_dir)!r} was trained with --safety-layer but has no "
                            f"{SAFETY_LAYER_FILE}; valid: a run directory written by cmdp train --safety-layer")
    saved = load_checkpoint(path)
    spec = saved["spec"]
    model = ConstraintModel(int(spec["obs_dim"]), int(spec["act_dim"]), int(spec["n_constraints"]),
                            tuple(int(h) for h in spec["hidden"]), str(spec["activation"]))
    model.load_state_dict(saved["state"])
    model.eval()
    model.refresh_numpy()
    return model


def wrapper_for(config: Any, model: ConstraintModel) -> Wrapper:
    """env -> SafetyLayer(env) with the run's margin, backend and logging settings."""
    def wrap(env: gym.Env) -> gym.Env:
        return SafetyLayer(env, model, margin=config.safety_margin, backend=config.safety_backend,
                           log=config.safety_log)
    return wrap


def training_wrapper(config: Any, run_dir: Path, resume: bool, save: bool) -> Wrapper | None:
    """None without ``config.safety_layer``; else the wrapper with the model fitted now (and saved when
    ``save``), or, when resuming a run that saved one, the saved model."""
    if not config.safety_layer:
        return None
    if resume and (Path(run_dir) / SAFETY_LAYER_FILE).exists():
        return wrapper_for(config, load_model(run_dir))
    model, report = pretrain(config.task, config.safety_pretrain_steps, config.safety_fit_epochs,
                             config.safety_hidden, config.seed)
    print(f"safety layer: fitted on {report.train_samples} random-action transitions; held-out RMSE of c(s') "
          f"{report.rmse_all:.4g} (action-blind c(s') = c(s): {report.rmse_blind_all:.4g})")
    if save:
        save_model(Path(run_dir), model, report)
    return wrapper_for(config, model)


def wrap_for_run(env: gym.Env, config: Any, run_dir: str | Path) -> gym.Env:
    """``env`` as the run trained on it: wrapped in its saved safety layer when it had one."""
    if not getattr(config, "safety_layer", False):
        return env
    return wrapper_for(config, load_model(Path(run_dir)))(env)
