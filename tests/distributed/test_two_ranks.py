"""Two gloo processes on this machine (one session, ``rank_worker.py checks``): the ranks' gradients, pooled
statistics and whole training runs, each compared with the other rank and with a one-process computation."""

import csv

import numpy as np
import pytest
import torch

from cmdp.checkpoint import latest_checkpoint, load_checkpoint


@pytest.fixture(scope="module")
def ranks(tmp_path_factory, start_ranks):
    out = tmp_path_factory.mktemp("two_ranks")
    return out, start_ranks("checks", out)


def progress(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_gradient_of_two_equal_halves_is_the_whole_batch_gradient(ranks):
    _, (r0, r1) = ranks
    for r in (r0, r1):
        h = r["halves"]
        assert not torch.allclose(h["local"], h["whole"], atol=1e-4)  # each half alone is not the answer
        torch.testing.assert_close(h["reduced"], h["whole"], rtol=1e-5, atol=1e-6)
    assert torch.equal(r0["halves"]["reduced"], r1["halves"]["reduced"])


def test_uneven_split_is_weighted_by_sample_count(ranks):
    _, (r0, r1) = ranks
    for r in (r0, r1):  # 3 samples on rank 0, 1 on rank 1
        torch.testing.assert_close(r["three_one"]["reduced"], r["three_one"]["whole"], rtol=1e-5, atol=1e-6)
        plain_mean = r["three_one_unweighted"]["reduced"]
        assert (plain_mean - r["three_one"]["whole"]).abs().max() > 1e-3  # what weighting by rank would give


def test_advantage_standardisation_uses_every_ranks_samples(ranks):
    _, (r0, r1) = ranks
    adv = np.concatenate([r0["pooled"]["adv"], r1["pooled"]["adv"]])
    adv_c = np.concatenate([r0["pooled"]["adv_c"], r1["pooled"]["adv_c"]])
    assert r0["pooled"]["moments"] == r1["pooled"]["moments"]
    np.testing.assert_allclose(r0["pooled"]["moments"], (adv.mean(), adv.std(), adv_c.mean()), rtol=1e-12)


def test_episode_statistics_are_means_over_every_ranks_episodes(ranks):
    _, (r0, r1) = ranks
    e0, e1 = np.array(r0["pooled"]["episodes"]), np.array(r1["pooled"]["episodes"])  # 3 and 1 episodes
    in_progress = np.array([[1.0, 0.5, 3, 0.4], [2.0, 0.0, 4, 0.2], [2.0, 0.5, 3, 0.4], [2.0, 0.25, 5, 0.2]])
    expected = {"both_finished": (np.concatenate([e0, e1]).mean(0), 4), "one_finished": (e1.mean(0), 1),
                "recent_only": (np.concatenate([e0, e1]).mean(0), 0), "in_progress": (in_progress.mean(0), 0)}
    for case, (means, count) in expected.items():
        assert r0["pooled"]["episode_stats"][case] == r1["pooled"]["episode_stats"][case], case
        np.testing.assert_allclose(r0["pooled"]["episode_stats"][case][:4], means, rtol=1e-12, err_msg=case)
        assert r0["pooled"]["episode_stats"][case][4] == count, case
    rank_means = (e0.mean(0) + e1.mean(0)) / 2  # averaging the ranks' means would weigh 1 episode as 3
    assert not np.allclose(r0["pooled"]["episode_stats"]["both_finished"][:4], rank_means)


def test_observation_statistics_are_identical_on_every_rank_and_pool_all_observations(ranks):
    _, (r0, r1) = ranks
    p0, p1 = r0["pooled"], r1["pooled"]
    assert np.array_equal(p0["obs_mean"], p1["obs_mean"]) and np.array_equal(p0["obs_var"], p1["obs_var"])
    assert np.array_equal(p0["normalized_at"], p1["normalized_at"])  # every step normalised identically
    everything = np.concatenate([p0["obs"].reshape(-1, 4), p1["obs"].reshape(-1, 4)])
    assert p0["obs_count"] == len(everything) == 2 * (37 + 30)
    np.testing.assert_allclose(p0["obs_mean"], everything.mean(0), rtol=1e-12)
    np.testing.assert_allclose(p0["obs_var"], everything.var(0), rtol=1e-10)
    # During the epoch, step t is normalised with the statistics of both ranks' first 16 m steps, where m is
    # the number of 16-step blocks that ended before the block in flight.
    for t, row in enumerate(p0["normalized_at"]):
        m = max(0, (t + 1) // 16 - 1)
        seen = np.concatenate([p0["obs"][: 16 * m].reshape(-1, 4), p1["obs"][: 16 * m].reshape(-1, 4)])
        mean, var = (seen.mean(0), seen.var(0)) if len(seen) else (np.zeros(4), np.ones(4))
        np.testing.assert_allclose(row, (1 - mean) / np.sqrt(var + 1e-8), rtol=1e-5, err_msg=f"step {t}")


def test_ppo_lag_ranks_stay_bitwise_identical_on_an_uneven_split(ranks):
    out, (r0, r1) = ranks
    assert torch.equal(r0["ppo_lag"]["params"], r1["ppo_lag"]["params"])
    assert r0["ppo_lag"]["multiplier"] == r1["ppo_lag"]["multiplier"]  # from the pooled episode costs
    assert r0["ppo_lag"]["multiplier"]["lam"] != 0.001  # it moved from its initial value
    assert [b[0] for b in r0["ppo_lag"]["batches"]] == [102] * 3  # 101 vector steps of 2 envs: 51 + 50
    assert [b[0] for b in r1["ppo_lag"]["batches"]] == [100] * 3
    for a, b in zip(r0["ppo_lag"]["batches"], r1["ppo_lag"]["batches"], strict=True):
        assert a[1] != b[1]  # each rank sampled its own envs
        assert abs(102 * a[2] + 100 * b[2]) < 1e-4 * 202  # advantages standardised over both ranks' samples
    state = load_checkpoint(latest_checkpoint(out / "ppo_lag")[1])  # the resumed run's last one
    assert len(state["ranks"]) == 2
    assert not torch.equal(state["ranks"][0]["torch_rng"], state["ranks"][1]["torch_rng"])


def test_resumed_ppo_lag_run_continues_on_every_rank(ranks):
    out, (r0, r1) = ranks
    assert torch.equal(r0["ppo_lag_resumed"]["params"], r1["ppo_lag_resumed"]["params"])
    assert not torch.equal(r0["ppo_lag_resumed"]["params"], r0["ppo_lag"]["params"])
    assert [len(r["ppo_lag_resumed"]["batches"]) for r in (r0, r1)] == [1, 1]  # only epoch 4 was left
    rows = progress(out / "ppo_lag" / "progress.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    assert [int(r["total_steps"]) for r in rows] == [202, 404, 606, 808]
    final = load_checkpoint(latest_checkpoint(out / "ppo_lag")[1])
    assert torch.equal(torch.cat([p.reshape(-1) for p in final["agent"].values()]),
                       r0["ppo_lag_resumed"]["params"])


@pytest.mark.parametrize("name", ["cpo", "cpo_allreduce"])
def test_cpo_ranks_stay_bitwise_identical(ranks, name):
    """Catches a CPO update whose ranks diverge (learner: a missed state broadcast; allreduce: an
    un-reduced Fisher product or line-search decision)."""
    out, (r0, r1) = ranks
    assert "error" not in r0[name] and "error" not in r1[name], (r0[name], r1[name])
    assert torch.equal(r0[name]["params"], r1[name]["params"])
    rows = progress(out / name / "progress.csv")
    assert [int(r["total_steps"]) for r in rows] == [202, 404, 606]
    assert any(float(r["ls_accepted"]) == 1.0 for r in rows)  # the policy did move


def test_learner_update_is_the_one_process_update_on_the_pooled_batch(ranks):
    """Catches a learner mode that updates on rank 0's samples only, concatenates the ranks out of order or
    drops a field, or leaves the other ranks with stale parameters, optimiser moments or multiplier."""
    _, (r0, r1) = ranks
    a, b = r0["learner_update"], r1["learner_update"]
    assert a["pooled"]["n"] == b["pooled"]["n"] == 50
    assert torch.equal(a["pooled"]["params"], b["pooled"]["params"])  # the reference itself agrees
    for r in (a, b):
        assert torch.equal(r["params"], a["pooled"]["params"])  # bit for bit the one-process update
        assert r["multiplier"] == a["pooled"]["multiplier"] and r["metrics"] == a["pooled"]["metrics"]
    assert not torch.equal(a["params"], a["own"]["params"])  # rank 0's 30 samples alone give another answer
    for key in ("exp_avg", "exp_avg_sq"):
        assert torch.equal(a["adam"]["adam"][key], b["adam"]["adam"][key])
    assert a["multiplier"]["lam"] != 0.001  # the multiplier moved (cost 30 over the limit 25)


def test_allreduce_ppo_lag_ranks_stay_bitwise_identical(ranks):
    """Catches a gradient all-reduce that leaves the ranks' parameters apart (--dist-update allreduce)."""
    _, (r0, r1) = ranks
    a, b = r0["ppo_lag_allreduce"], r1["ppo_lag_allreduce"]
    assert torch.equal(a["params"], b["params"]) and a["multiplier"] == b["multiplier"]
    assert not torch.equal(a["params"], r0["ppo_lag"]["params"])  # another update than the learner's
