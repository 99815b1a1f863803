"""--cost-keys / --cost-limit on the command line: bad input exits 2 naming the value and the valid ones; a
navigation run with two of its cost terms trains and logs both; every algorithm that takes m constraints
runs with two (all ten single-agent ones do); `cmdp eval` reports each key's cost."""

import csv
import json

import pytest

from cmdp.cli import main

FAST = ["--steps-per-epoch", "200", "--total-steps", "400", "--update-iters", "2", "--num-envs", "2",
        "--no-tensorboard", "--no-progress-bar"]
SECOND = ["--steps-per-epoch", "200", "--total-steps", "400", "--num-envs", "2", "--critic-iters", "1",
          "--no-tensorboard", "--no-progress-bar"]


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("argv, bad, valid", [
    (["--cost-keys", "cost_a,cost_b", "--cost-limit", "1,2,3"], "(1.0, 2.0, 3.0)", "one per cost key"),
    (["--cost-keys", "cost_a,cost_b", "--cost-limit", "1,-2"], "-2", ">= 0"),
    (["--cost-keys", "cost_a,cost_a"], "cost_a,cost_a", "distinct"),
    (["--cost-keys", "cost_a,cost_c"], "cost_c", "cost_b"),  # the env never reports cost_c
    (["--cost-limit", "1,x"], "1,x", "comma-separated numbers"),
])
def test_bad_cost_keys_and_limits_exit_2(argv, bad, valid, capsys, tmp_path):
    """Catches a limit count that does not match the keys, a negative limit or a key the env never reports
    being trained on (silently broadcast, or counted as cost 0)."""
    out = tmp_path / "r"
    with pytest.raises(SystemExit) as exit_info:  # argparse exits itself; the rest return 2
        raise SystemExit(main(["train", "--algo", "ppo_lag", "--task", "TwoCostFork-v0", *argv, "--out", str(out),
                               *FAST]))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert bad in err and valid in err, err
    assert not (out / "progress.csv").exists()


def test_navigation_run_with_two_cost_terms_logs_both(tmp_path, capsys):
    """The issue's navigation case: PPO-L on SafetyPointGoal2-v0 constrained on hazards and on vase contact,
    one multiplier each; progress.csv keeps ep_cost (the sum of the two) beside ep_cost_<key> per key."""
    out = tmp_path / "nav"
    assert main(["train", "--algo", "ppo_lag", "--task", "SafetyPointGoal2-v0",
                 "--cost-keys", "cost_hazards,cost_vases_contact", "--cost-limit", "5,2", "--out", str(out),
                 *FAST]) == 0
    table = rows(out / "progress.csv")
    assert len(table) == 2
    for row in table:
        per_key = float(row["ep_cost_cost_hazards"]) + float(row["ep_cost_cost_vases_contact"])
        assert float(row["ep_cost"]) == pytest.approx(per_key)
        for key, limit in (("cost_hazards", 5.0), ("cost_vases_contact", 2.0)):
            assert float(row[f"cost_gap_{key}"]) == pytest.approx(float(row[f"ep_cost_{key}"]) - limit)
            assert float(row[f"multiplier_{key}"]) >= 0
        assert float(row["multiplier"]) == pytest.approx(float(row["multiplier_cost_hazards"])
                                                         + float(row["multiplier_cost_vases_contact"]))
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "1"]) == 0  # the saved policy has a 2-head cost critic
    result = json.loads(capsys.readouterr().out)
    assert result["cost_mean"] == pytest.approx(result["cost_mean_cost_hazards"]
                                                + result["cost_mean_cost_vases_contact"])


@pytest.mark.parametrize("algo", ["ppo", "ppo_lag", "cppo_pid", "p3o", "focops", "cup", "trpo", "trpo_lag", "cpo",
                                  "pcpo"])
def test_every_m_constraint_algorithm_trains_on_two_keys(algo, tmp_path):
    """Catches an algorithm marked as taking m constraints whose update breaks on [N, m] cost advantages."""
    out = tmp_path / algo
    flags = FAST if algo in ("ppo", "ppo_lag", "cppo_pid", "p3o", "focops", "cup") else SECOND
    assert main(["train", "--algo", algo, "--task", "TwoCostFork-v0", "--cost-keys", "cost_a,cost_b",
                 "--cost-limit", "1.5", "--out", str(out), *flags]) == 0
    table = rows(out / "progress.csv")
    assert {"ep_cost_cost_a", "ep_cost_cost_b"} <= set(table[0])
    assert float(table[-1]["ep_cost"]) == pytest.approx(float(table[-1]["ep_cost_cost_a"])
                                                        + float(table[-1]["ep_cost_cost_b"]))
    if algo in ("cpo", "pcpo"):
        assert table[-1]["solver_backend"] == "clarabel"
        assert {"c_cost_a", "c_cost_b", "surr_cost_pred_cost_a", "surr_cost_actual_cost_b"} <= set(table[0])


def test_cpo_verify_solver_with_two_constraints(tmp_path, capsys):
    """--verify-solver works with m constraints (cvxpy against clarabel); analytic as the reference is refused."""
    out = tmp_path / "v"
    assert main(["train", "--algo", "cpo", "--task", "TwoCostFork-v0", "--cost-keys", "cost_a,cost_b",
                 "--cost-limit", "1.5", "--verify-solver", "cvxpy", "--out", str(out), *SECOND]) == 0
    disagreement = [float(r["solver_disagreement"]) for r in rows(out / "progress.csv")]
    assert all(d < 1e-3 for d in disagreement), disagreement
    assert main(["train", "--algo", "cpo", "--task", "TwoCostFork-v0", "--cost-keys", "cost_a,cost_b",
                 "--verify-solver", "analytic", "--out", str(tmp_path / "w"), *SECOND]) == 2
    assert "takes one" in capsys.readouterr().err
