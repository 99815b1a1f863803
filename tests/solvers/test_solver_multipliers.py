"""Lagrange-multiplier updates: the paper's projected gradient, Adam (against torch.optim.Adam), PID and the
capped projected gradient of FOCOPS and CUP."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cmdp.solvers import (
    AdamMultiplier,
    PIDMultiplier,
    ProjectedGradientMultiplier,
    make_multiplier,
)
from cmdp.solvers.multipliers import MULTIPLIER_KINDS, CappedMultiplier

LIMIT = 25.0


def costs(seed: int, k: int = 60) -> list[float]:
    """Episode costs that cross the limit both ways, so the multiplier rises, falls and hits 0."""
    rng = np.random.default_rng(seed)
    return list(LIMIT - 15 * np.sin(np.arange(k) / 6.0) + rng.normal(0, 5, size=k))


def test_projected_gradient_is_equation_12() -> None:
    mult = ProjectedGradientMultiplier(init=0.3, lr=0.05)
    lam = 0.3
    for cost in costs(0):
        lam = max(0.0, lam + 0.05 * (cost - LIMIT))
        assert mult.update(cost, LIMIT) == pytest.approx(lam, abs=1e-15) == mult.value
    assert min(ProjectedGradientMultiplier().update(0.0, LIMIT), 1.0) == 0.0  # projected onto lam >= 0


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(("init", "lr", "betas"), [(0.001, 0.035, (0.9, 0.999)), (1.0, 0.2, (0.5, 0.9))])
def test_adam_matches_torch_adam_with_the_clamp(seed: int, init: float, lr: float, betas) -> None:
    ours = AdamMultiplier(init=init, lr=lr, betas=betas, eps=1e-8)
    lam = torch.nn.Parameter(torch.tensor(init, dtype=torch.float64))
    optim = torch.optim.Adam([lam], lr=lr, betas=betas, eps=1e-8)
    hit_zero = False
    for cost in costs(seed):
        optim.zero_grad()
        loss = -lam * (cost - LIMIT)  # the loss SafePO/OmniSafe minimise
        loss.backward()
        optim.step()
        with torch.no_grad():
            lam.clamp_(min=0.0)
        value = ours.update(cost, LIMIT)
        assert value == pytest.approx(float(lam.detach()), rel=1e-12, abs=1e-14)
        hit_zero |= value == 0.0
    assert hit_zero  # the clamp was exercised


def _pid_reference(errors_costs, kp, ki, kd, d_delay, a_p, a_d, init):
    """PID of Stooke et al. written out with plain lists (independent of the deque in the class; the numbers
    it gives are pinned by hand in test_pid_all_three_terms_by_hand)."""
    integral, p_ema, cost_ema, history, out = init, 0.0, 0.0, [0.0], []
    for cost, limit in errors_costs:
        e = cost - limit
        integral = max(0.0, integral + ki * e)
        p_ema = a_p * p_ema + (1 - a_p) * e
        cost_ema = a_d * cost_ema + (1 - a_d) * cost
        delayed = history[max(0, len(history) - d_delay)]
        out.append(max(0.0, kp * p_ema + integral + kd * max(0.0, cost_ema - delayed)))
        history.append(cost_ema)
    return out


@pytest.mark.parametrize(
    ("kp", "ki", "kd", "d_delay"),
    [
        (0.1, 0.01, 0.01, 10),
        (1.0, 0.0, 0.0, 10),
        (0.0, 0.05, 0.0, 10),
        (0.0, 0.0, 2.0, 3),
        (0.0, 0.0, 2.0, 1),
    ],
)
def test_pid_matches_the_written_out_controller(kp, ki, kd, d_delay) -> None:
    seq = [(c, LIMIT) for c in costs(2)]
    pid = PIDMultiplier(kp=kp, ki=ki, kd=kd, d_delay=d_delay, init=0.2)
    assert pid.value == 0.2  # before any update: the integral term alone
    expected = _pid_reference(seq, kp, ki, kd, d_delay, 0.95, 0.95, 0.2)
    got = [pid.update(c, lim) for c, lim in seq]
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)


def test_pid_proportional_term_by_hand() -> None:
    pid = PIDMultiplier(kp=2.0, ki=0.0, kd=0.0, pid_delta_p_ema_alpha=0.5)
    assert pid.update(LIMIT + 4, LIMIT) == pytest.approx(2.0 * 0.5 * 4)  # EMA 0.5 * 0 + 0.5 * 4
    assert pid.update(LIMIT + 4, LIMIT) == pytest.approx(2.0 * 3.0)  # 0.5 * 2 + 0.5 * 4
    assert pid.update(LIMIT - 100, LIMIT) == 0.0  # never negative


def test_pid_all_three_terms_by_hand() -> None:
    """Four updates worked out by hand (kp 1, ki 0.1, kd 1, delay 2, both EMAs 0.5, limit 10, costs 14, 18,
    6, 10), independent of the class's deque and of _pid_reference:
    1: e 4, I 0.4, P 2, D_c 7 vs 0 -> 2 + 0.4 + 7 = 9.4;     2: e 8, I 1.2, P 5, D_c 12.5 vs 0 -> 18.7;
    3: e -4, I 0.8, P 0.5, D_c 9.25 vs 7 -> 0.5 + 0.8 + 2.25 = 3.55;   4: e 0, P 0.25, D_c 9.625 vs 12.5 -> 1.05.
    A derivative compared with the wrong epoch (delay off by one), an integral that is not clipped at 0 or
    an EMA with alpha and 1 - alpha swapped gives other numbers."""
    pid = PIDMultiplier(kp=1.0, ki=0.1, kd=1.0, d_delay=2, pid_delta_p_ema_alpha=0.5, pid_delta_d_ema_alpha=0.5)
    got = [pid.update(cost, 10.0) for cost in (14.0, 18.0, 6.0, 10.0)]
    np.testing.assert_allclose(got, [9.4, 18.7, 3.55, 1.05], rtol=1e-12)


def test_pid_with_no_averaging_and_delay_one_is_stooke_algorithm_2() -> None:
    """Both EMAs off and d_delay 1 give Stooke et al.'s Algorithm 2: lam = (kp e + I + kd (J_c - J_c,prev)_+)_+,
    I = (I + ki e)_+, J_c,prev = 0 before the first update. By hand (kp 1, ki 0.1, kd 1, limit 25, costs 30, 35,
    20): 5 + 0.5 + 30 = 35.5; 10 + 1.5 + 5 = 16.5; (-5 + 1.0 + 0)_+ = 0. The derivative on a window or an EMA
    left on fails (docs/algorithms.md section 4)."""
    pid = PIDMultiplier(kp=1.0, ki=0.1, kd=1.0, d_delay=1, pid_delta_p_ema_alpha=0.0, pid_delta_d_ema_alpha=0.0)
    np.testing.assert_allclose([pid.update(c, 25.0) for c in (30.0, 35.0, 20.0)], [35.5, 16.5, 0.0], rtol=1e-12)


def test_pid_clipping_options() -> None:
    big = [(LIMIT + 1000.0, LIMIT)] * 5
    diff = PIDMultiplier(kp=1.0, ki=1.0, diff_norm=True)
    assert all(diff.update(c, lim) <= 1.0 for c, lim in big) and diff.value == 1.0
    capped = PIDMultiplier(kp=1.0, ki=1.0, sum_norm=False, diff_norm=False, penalty_max=7.0)
    assert [capped.update(c, lim) for c, lim in big][-1] == 7.0
    uncapped = PIDMultiplier(kp=1.0, ki=1.0, sum_norm=True, penalty_max=7.0)  # sum_norm: no cap
    assert [uncapped.update(c, lim) for c, lim in big][-1] > 7.0


@pytest.mark.parametrize("kind", MULTIPLIER_KINDS)
def test_state_dict_round_trip_continues_identically(kind: str) -> None:
    seq = costs(3, 30)
    a = make_multiplier(kind)
    for cost in seq[:15]:
        a.update(cost, LIMIT)
    b = make_multiplier(kind, **({"lr": 0.9} if kind != "pid" else {"kp": 5.0}))  # different settings
    b.load_state_dict(a.state_dict())
    assert b.value == a.value
    for cost in seq[15:]:
        assert b.update(cost, LIMIT) == a.update(cost, LIMIT)


def test_make_multiplier_and_bad_arguments() -> None:
    assert isinstance(make_multiplier("projected", lr=0.1), ProjectedGradientMultiplier)
    assert make_multiplier("adam", init=0.5).value == 0.5
    with pytest.raises(ValueError, match=r"unknown multiplier kind 'sgd'; valid kinds: \['projected', 'adam', 'pid'\]"):
        make_multiplier("sgd")
    with pytest.raises(ValueError, match="lr must be > 0"):
        AdamMultiplier(lr=0.0)
    with pytest.raises(ValueError, match="betas must be two numbers"):
        AdamMultiplier(betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="d_delay must be an integer >= 1"):
        PIDMultiplier(d_delay=0)
    with pytest.raises(ValueError, match="ep_cost must be finite"):
        ProjectedGradientMultiplier().update(float("nan"), LIMIT)
    with pytest.raises(ValueError, match="state dict is for a 'adam' multiplier"):
        PIDMultiplier().load_state_dict(AdamMultiplier().state_dict())


def test_capped_multiplier_follows_the_clipped_recurrence_and_resumes():
    """nu <- clip(nu + 0.1 (J_c - 25), 0, 2), worked by hand: 50 -> 2 (2.5 capped), 50 -> 2 (the state is
    capped, not only the value read: an uncapped state would be 5), 24 -> 1.9, 10 -> 0.4, 26 -> 0.5,
    0 -> 0 (-2 projected), 0 -> 0, 30 -> 0.5. A cap on the value only, or no projection at 0, fails."""
    nu = CappedMultiplier(0.0, 0.1, 2.0)
    got = [nu.update(cost, 25.0) for cost in [50.0, 50.0, 24.0, 10.0, 26.0, 0.0, 0.0, 30.0]]
    np.testing.assert_allclose(got, [2.0, 2.0, 1.9, 0.4, 0.5, 0.0, 0.0, 0.5], rtol=1e-12, atol=1e-15)
    resumed = CappedMultiplier(0.0, 0.1, 2.0)
    resumed.load_state_dict(nu.state_dict())
    assert resumed.update(27.0, 25.0) == nu.update(27.0, 25.0) == pytest.approx(0.7)


def test_capped_multiplier_starts_at_most_at_its_cap_and_refuses_a_bad_cap() -> None:
    """init above the cap starts at the cap (FOCOPS's nu_init is checked against nu_max, a direct user is not);
    a cap <= 0 or NaN would leave nu pinned at 0 or unbounded, so it is refused by name."""
    assert CappedMultiplier(5.0, 0.1, 2.0).value == 2.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="upper must be"):
            CappedMultiplier(0.0, 0.1, bad)
