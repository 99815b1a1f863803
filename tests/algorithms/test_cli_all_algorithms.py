"""Every algorithm the CLI knows runs 2 epochs on SafetyHopperVelocity-v1 from ``cmdp train`` (in-process),
exits 0 and logs one progress.csv row per epoch with finite contract columns.

An algorithm whose module is not written yet is an expected failure, only while its file is missing: the
test turns real as soon as the module lands."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import math

import pytest

from cmdp.algorithms import ALGORITHMS, MULTI_AGENT_ALGORITHMS, algorithm_class
from cmdp.cli import main

STEPS_PER_EPOCH = 2000
# Small inner loops where an algorithm has them (flag -> value), so each run takes a couple of seconds.
FAST_SETTINGS = {"update_iters": 2, "cup_update_iters": 2, "critic_iters": 2, "cg_iters": 5}


def module_written(name: str) -> bool:
    return importlib.util.find_spec(ALGORITHMS[name].split(":")[0]) is not None


def params() -> list:
    missing = pytest.mark.xfail(reason="module not written yet", strict=True)
    return [pytest.param(name, marks=() if module_written(name) else missing, id=name) for name in ALGORITHMS
            if name not in MULTI_AGENT_ALGORITHMS]  # those: tests/multi_agent/test_cli.py


@pytest.mark.parametrize("algo", params())
def test_two_epochs_on_hopper_from_the_cli(algo, tmp_path):
    fields = {f.name for f in dataclasses.fields(algorithm_class(algo).Config)}
    fast = [arg for name, value in FAST_SETTINGS.items() if name in fields
            for arg in ("--" + name.replace("_", "-"), str(value))]
    out = tmp_path / algo
    code = main(["train", "--algo", algo, "--task", "SafetyHopperVelocity-v1", "--seed", "1",
                 "--total-steps", str(2 * STEPS_PER_EPOCH), "--steps-per-epoch", str(STEPS_PER_EPOCH),
                 "--out", str(out), "--no-tensorboard", "--no-progress-bar", *fast])
    assert code == 0
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert [int(r["total_steps"]) for r in rows] == [STEPS_PER_EPOCH, 2 * STEPS_PER_EPOCH]
    for row in rows:
        for column in ("ep_return", "ep_cost", "ep_length", "kl"):
            assert math.isfinite(float(row[column])), (column, row[column])
