"""The multi-agent algorithms from ``cmdp train``: two tiny epochs of each on a Safe MaMuJoCo task, the
progress.csv columns, refusing a mismatched algorithm/task pair and an env without "cost", and resuming a
killed run without a lost or duplicated epoch."""

from __future__ import annotations

import csv
import json
import math

import pytest
from _ma_user_tasks import TwoAgentStub

import cmdp
import tasks.multi_agent as ma
from cmdp.algorithms import MULTI_AGENT_ALGORITHMS
from cmdp.cli import main
from cmdp.errors import BadInputError
from tests._killed_run import train_until_killed

TASK = "Safety2x3HalfCheetahVelocity-v0"
TINY = ["--num-envs", "2", "--total-steps", "400", "--steps-per-epoch", "200", "--hidden", "16",
        "--no-tensorboard", "--no-progress-bar"]
FAST = {"update_iters": "2", "critic_iters": "1", "cg_iters": "3", "line_search_steps": "3"}


def rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fast_flags(algo: str) -> list[str]:
    from dataclasses import fields

    from cmdp.algorithms import algorithm_class

    names = {f.name for f in fields(algorithm_class(algo).Config)}
    return [x for k, v in FAST.items() if k in names for x in ("--" + k.replace("_", "-"), v)]


@pytest.mark.parametrize("algo", MULTI_AGENT_ALGORITHMS)
def test_two_epochs_on_safe_mamujoco_from_the_cli(algo, tmp_path):
    """Each algorithm trains 2 epochs on Safety2x3HalfCheetahVelocity-v0 and logs the contract columns (team
    episode return and cost) plus per-agent ones. Catches an algorithm that cannot run end to end on a real
    MuJoCo team task, or loses the per-agent columns."""
    out = tmp_path / algo
    extra = ["--verify-solver", "cvxpy"] if algo == "macpo" else []
    assert main(["train", "--algo", algo, "--task", TASK, "--out", str(out), *TINY, *fast_flags(algo), *extra]) == 0
    got = rows(out / "progress.csv")
    assert [int(r["epoch"]) for r in got] == [1, 2]
    for r in got:
        for column in ("ep_return", "ep_cost", "ep_length", "kl", "kl_agent_0", "kl_agent_1", "ep_cost_agent_1"):
            assert math.isfinite(float(r[column])), (column, r[column])
    if algo == "mappo_lag":
        assert "multiplier_agent_0" in got[0] and "multiplier_agent_1" in got[0]
    if algo in ("happo", "hatrpo", "mappo_lag", "macpo"):  # the first agent of the order trains with M = 1
        for r in got:
            m = [float(r[f"m_mean_agent_{i}"]) for i in (0, 1)]
            assert m.count(1.0) == 1, m
    if algo == "macpo":
        for column in ("case_agent_0", "case_agent_1", "solver_disagreement_agent_0", "multiplier_agent_1"):
            assert column in got[0]
        assert float(got[-1]["solver_disagreement"]) < 1e-3


def test_mismatched_algorithm_and_task_exit_2_naming_what_fits(capsys, tmp_path):
    """A single-agent algorithm on a multi-agent task and the reverse are bad input (exit 2), and the message
    names the algorithms / tasks that fit. Catches a run that starts and crashes inside the sampler."""
    assert main(["train", "--algo", "ppo_lag", "--task", TASK, "--out", str(tmp_path / "a"), *TINY]) == 2
    err = capsys.readouterr().err
    assert "multi-agent task" in err and "mappo_lag" in err and "macpo" in err
    assert main(["train", "--algo", "mappo_lag", "--task", "SafetyHopperVelocity-v1", "--out",
                 str(tmp_path / "b"), *TINY]) == 2
    err = capsys.readouterr().err
    assert "single-agent task" in err and TASK in err and "ppo_lag" in err
    assert main(["train", "--algo", "macpo", "--task", "SafeTwoAgentTabular-v0", "--solver", "osqp",
                 "--out", str(tmp_path / "c"), *TINY]) == 2  # a PCPO-only backend for a CPO subproblem
    assert "valid for CPO" in capsys.readouterr().err


class NoCostEnv(TwoAgentStub):
    """Two agents, a valid team env except that its infos never carry "cost"."""

    metadata = {"name": "no_cost_v0"}
    step_info: dict = {}


def test_env_without_cost_is_refused(capsys, tmp_path):
    """A ParallelEnv whose infos lack "cost" stops the run with exit 2 and a message naming the missing key
    (never trained on as cost 0). Catches a sampler that defaults the cost."""
    if "TestNoCost-v0" not in ma.task_ids():
        ma.register("TestNoCost-v0", NoCostEnv)
    assert main(["train", "--algo", "mappo", "--task", "TestNoCost-v0", "--out", str(tmp_path / "r"), *TINY]) == 2
    err = capsys.readouterr().err
    assert "'cost'" in err and "agent_0" in err


def test_killed_run_resumes_without_lost_or_duplicated_epochs(tmp_path):
    """A MAPPO-L run on the tabular team task killed mid-way resumes from its last checkpoint; progress.csv then
    has every epoch once. Catches a resume that restarts, skips or repeats epochs, or a multi-agent state
    (per-agent optimisers, normalisers, the order's random stream) that does not round-trip a checkpoint."""
    out = tmp_path / "run"
    args = ["train", "--algo", "mappo_lag", "--task", "SafeTwoAgentTabular-v0", "--total-steps", "8000",
            "--steps-per-epoch", "400", "--update-iters", "2", "--critic-iters", "1", "--checkpoint-every", "2",
            "--out", str(out), "--no-tensorboard", "--no-progress-bar"]
    progress = out / "progress.csv"
    before = train_until_killed(args, progress)
    assert 5 <= len(before) < 20, "the run should have been killed mid-way"
    assert main([*args, "--resume"]) == 0
    assert [int(r["epoch"]) for r in rows(progress)] == list(range(1, 21))


def test_eval_of_a_multi_agent_run(capsys, tmp_path):
    """``cmdp eval`` of a multi-agent run plays the team's deterministic policy on fresh envs and reports
    finite team return and cost; ``cmdp.load`` refuses it by name, not with a traceback; ``cmdp render`` draws
    the team on the tabular task. Catches an eval that rebuilds the wrong networks (critic input, normalisers)
    from a checkpoint."""
    out = tmp_path / "team"
    assert main(["train", "--algo", "happo", "--task", "SafeTwoAgentTabular-v0", "--out", str(out), *TINY]) == 0
    assert main(["eval", str(out), "--episodes", "3"]) == 0
    result = json.loads((out / "eval.json").read_text())
    assert result["episodes"] == 3 and math.isfinite(result["return_mean"]) and math.isfinite(result["cost_mean"])
    with pytest.raises(BadInputError, match="multi-agent run"):
        cmdp.load(out)
    capsys.readouterr()
    assert main(["render", str(out), "--steps", "4", "--out", str(tmp_path / "x.gif")]) == 0
    assert (tmp_path / "x.gif").stat().st_size > 0


def test_benchmark_grid_and_report_of_multi_agent_runs(tmp_path):
    """``cmdp benchmark`` runs a small multi-agent grid (MAPPO-L and MACPO on the tabular team task) and
    ``cmdp report`` draws it. Catches a grid runner or report that assumes single-agent runs."""
    grid = tmp_path / "grid"
    assert main(["benchmark", "--algos", "mappo_lag,macpo", "--tasks", "SafeTwoAgentTabular-v0", "--seeds", "0",
                 "--total-steps", "800", "--set", "steps_per_epoch=400", "--set", "critic_iters=1",
                 "--workers", "1", "--out", str(grid)]) == 0
    summary = rows(grid / "summary.csv")
    assert sorted(r["algo"] for r in summary) == ["macpo", "mappo_lag"]
    assert all(r["status"] == "done" for r in summary), summary
    assert main(["report", str(grid)]) == 0
    assert (grid / "report" / "report.md").exists()
