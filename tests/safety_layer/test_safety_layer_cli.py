"""``cmdp train --safety-layer`` end to end on SafetyBall1D-v0: the layer's model is saved with the run, the
progress has the violation count and the layer's columns, eval and render reload the layer, resume reuses it."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from cmdp.cli import main
from cmdp.run_files import PROGRESS_FILE, SAFETY_FIT_FILE, SAFETY_LAYER_FILE


def test_train_eval_render_and_resume_with_the_safety_layer(tmp_path, monkeypatch):
    """Catches a layer that is fitted but not saved (eval would then run without it), a progress.csv without
    the epoch's violation count, and a resume that refits instead of reusing the saved model."""
    out = tmp_path / "run"
    flags = ["train", "--algo", "ppo", "--task", "SafetyBall1D-v0", "--total-steps", "800", "--steps-per-epoch",
             "400", "--safety-layer", "--safety-pretrain-steps", "600", "--safety-fit-epochs", "2",
             "--safety-hidden", "8", "--out", str(out), "--no-progress-bar", "--no-tensorboard"]
    assert main(flags) == 0
    assert (out / SAFETY_LAYER_FILE).exists()
    fit = json.loads((out / SAFETY_FIT_FILE).read_text())
    assert fit["train_samples"] == 540 and len(fit["rmse"]) == 2  # one error per constraint
    progress = pd.read_csv(out / PROGRESS_FILE)
    for column in ("epoch_cost_sum", "safety_shift", "safety_projected", "safety_active", "safety_infeasible"):
        assert column in progress.columns
    assert json.loads((out / "config.json").read_text())["safety_layer"] is True
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    import cmdp.safety_layer.run as run_module

    loaded = []
    original = run_module.load_model
    monkeypatch.setattr(run_module, "load_model", lambda d: loaded.append(d) or original(d))
    assert main(["render", str(out), "--out", str(tmp_path / "p.gif"), "--steps", "3"]) == 0
    assert loaded  # render went through the saved layer
    monkeypatch.setattr(run_module, "pretrain", lambda *a, **k: pytest.fail("resume refitted the layer"))
    assert main([*flags[:6], "1200", *flags[7:], "--resume"]) == 0


def test_bad_safety_settings_exit_with_code_2(capsys):
    """A negative margin or an unknown projection backend is refused naming the valid values."""
    with pytest.raises(SystemExit) as err:
        main(["train", "--task", "SafetyBall1D-v0", "--safety-layer", "--safety-backend", "nope"])
    assert err.value.code == 2
    assert main(["train", "--task", "SafetyBall1D-v0", "--safety-layer", "--safety-margin", "-1"]) == 2
    assert "safety_margin" in capsys.readouterr().err


def test_safety_settings_without_the_layer_are_refused(capsys, tmp_path):
    """Catches a setting that is silently ignored: --safety-margin without --safety-layer would train an
    unprotected policy while the user believes the layer is on. The defaults alone pass validation."""
    assert main(["train", "--task", "SafetyBall1D-v0", "--safety-margin", "0.05", "--total-steps", "400",
                 "--steps-per-epoch", "400", "--out", str(tmp_path / "run"), "--no-progress-bar",
                 "--no-tensorboard"]) == 2
    err = capsys.readouterr().err
    assert "--safety-margin" in err and "--safety-layer" in err


def test_safety_layer_pretrains_on_a_user_task_with_its_kwargs(tmp_path):
    """Catches pre-training that builds the env by gymnasium id alone: a ``module:callable`` task would not
    resolve, and ``--task-kwargs`` (here 3 dimensions: 6 constraints instead of the default 2) would be lost."""
    out = tmp_path / "run"
    flags = ["train", "--algo", "ppo", "--task", "tasks.statewise_ball:make_statewise_ball", "--task-kwargs",
             '{"dims": 3}', "--total-steps", "400", "--steps-per-epoch", "400", "--safety-layer",
             "--safety-pretrain-steps", "300", "--safety-fit-epochs", "1", "--safety-hidden", "8", "--out", str(out),
             "--no-progress-bar", "--no-tensorboard"]
    assert main(flags) == 0
    fit = json.loads((out / SAFETY_FIT_FILE).read_text())
    assert len(fit["rmse"]) == 6  # lower and upper bound per coordinate, from the kwargs' 3 dimensions
