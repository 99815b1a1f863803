"""cmdp.solvers.driver on its own, with a spy around a real backend: what the backends are handed
(normalised units), which primitive each special case calls, how answers come back to the problem's units,
and that a backend failure yields NaN with ok=False. Expected steps are computed here with dense numpy."""

from __future__ import annotations

import numpy as np
import pytest
from _solver_cases import DELTA, cpo_instance, spd_matrix

from cmdp.solvers import CPOProblem, PCPOProblem
from cmdp.solvers.driver import run_cpo, run_pcpo
from cmdp.solvers.registry import Backend, Primitive, registered


class Spy(Backend):
    """Forwards to a real backend and records every call (primitive name, coordinates)."""

    def __init__(self, inner: Backend, fail: bool = False) -> None:
        self.inner, self.fail, self.calls = inner, fail, []
        for attribute in ("name", "problems", "reduced_system", "supports_full", "max_constraints",
                          "self_relaxing", "polishable"):
            setattr(self, attribute, getattr(inner, attribute))

    def _call(self, name, *args, **kwargs):
        self.calls.append((name, args))
        if self.fail:
            return Primitive(np.full(1, np.nan), np.nan, np.full(1, np.nan), "spy: numerical trouble", False)
        return getattr(self.inner, name)(*args, **kwargs)

    def trust_region_lp(self, coords, **options):
        return self._call("trust_region_lp", coords, **options)

    def trust_region_recovery(self, B, c, delta, metric, **options):
        return self._call("trust_region_recovery", B, c, delta, metric, **options)

    def projection(self, coords, **options):
        return self._call("projection", coords, **options)


def spy(name="analytic", fail=False) -> Spy:
    return Spy(registered()[name], fail)


def dense(instance):
    return CPOProblem(g=instance.g, b=instance.b, c=instance.c, delta=instance.delta, H=instance.H)


def test_the_backend_sees_normalised_units_and_the_answer_returns_in_the_problems():
    """The backend gets |g| = 1, delta = 1/2 and unit-metric-norm constraint rows whatever the scale of the
    problem; the step it answers is mapped back so that, in the problem's units, x is on both constraint
    boundaries and satisfies stationarity g = lam H x + nu b (checked with the dense H)."""
    rng = np.random.default_rng(0)
    inst = cpo_instance(rng, 6, 1e2, "both-active-c-pos")
    scale = 1e4  # a badly scaled problem: g and b large, c to match
    problem = CPOProblem(g=scale * inst.g, b=scale * inst.b, c=scale * inst.c, delta=inst.delta, H=inst.H)
    backend = spy()
    step = run_cpo(problem, backend)
    ((name, (coords,)),) = backend.calls
    assert name == "trust_region_lp"
    assert np.linalg.norm(coords.g) == pytest.approx(1.0) and coords.delta == 0.5
    np.testing.assert_allclose(np.linalg.norm(coords.B, axis=1), 1.0)  # identity metric in the span
    x, b = step.x, scale * inst.b
    assert step.ok and step.kind == "cpo"
    assert b @ x + scale * inst.c == pytest.approx(0.0, abs=1e-9 * scale * np.linalg.norm(inst.b) * np.linalg.norm(x))
    assert 0.5 * x @ inst.H @ x == pytest.approx(inst.delta, rel=1e-9)
    np.testing.assert_allclose(scale * inst.g, step.lam * inst.H @ x + step.nu[0] * b, rtol=1e-7,
                               atol=1e-9 * scale * np.linalg.norm(inst.g))


def test_a_constraint_that_misses_the_trust_region_goes_straight_to_recovery():
    """c far above what any step in the trust region can undo: the trust-region LP is not even asked, and
    the step is the recovery x = -sqrt(2 delta / s) H^-1 b."""
    inst = cpo_instance(np.random.default_rng(1), 5, 10.0, "infeasible", t=0.9)
    backend = spy()
    step = run_cpo(dense(inst), backend, formulation="reduced")
    assert [name for name, _ in backend.calls] == ["trust_region_recovery"]
    w = np.linalg.solve(inst.H, inst.b)
    np.testing.assert_allclose(step.x, -np.sqrt(2 * DELTA / (inst.b @ w)) * w, rtol=1e-9)
    assert step.kind == "recovery" and step.infeasible


def test_zero_gradient_asks_for_the_minimum_kl_feasible_point():
    """g = 0 and the policy violates the constraint by a little: the answer is the projection of 0 onto the
    half-space in the H metric, -(c / s) H^-1 b, and no trust-region LP is solved."""
    rng = np.random.default_rng(2)
    H = spd_matrix(rng, 4, 10.0)
    b = rng.normal(size=4)
    w = np.linalg.solve(H, b)
    c = 0.1 * np.sqrt(2 * DELTA * (b @ w))  # reachable inside the trust region
    backend = spy()
    step = run_cpo(CPOProblem(g=np.zeros(4), b=b, c=c, delta=DELTA, H=H), backend, formulation="reduced")
    assert [name for name, _ in backend.calls] == ["projection"]
    assert step.kind == "zero-gradient"
    np.testing.assert_allclose(step.x, -(c / (b @ w)) * w, rtol=1e-9)


def test_a_failing_backend_gives_nan_and_not_ok():
    inst = cpo_instance(np.random.default_rng(3), 5, 10.0, "both-active-c-neg")
    step = run_cpo(dense(inst), spy(fail=True), formulation="reduced")
    assert not step.ok and step.kind == "failed" and np.all(np.isnan(step.x))
    assert "numerical trouble" in step.status


def test_pcpo_with_inconsistent_constraints_projects_onto_their_least_squares_relaxation():
    """b.x + 1 <= 0 and -b.x + 1 <= 0 cannot both hold; the driver relaxes them to b.x = 0 and the step is
    the H-metric projection of the reward step x_r onto that hyperplane, x_r - (b.x_r / s) H^-1 b."""
    rng = np.random.default_rng(4)
    n = 5
    H = spd_matrix(rng, n, 10.0)
    g, b = rng.normal(size=n), rng.normal(size=n)
    problem = PCPOProblem(g=g, b=np.stack([b, -b]), c=np.array([1.0, 1.0]), delta=DELTA, H=H, metric="kl")
    step = run_pcpo(problem, spy("clarabel"), formulation="reduced")
    v, w = np.linalg.solve(H, g), np.linalg.solve(H, b)
    x_r = np.sqrt(2 * DELTA / (g @ v)) * v
    assert step.ok and step.infeasible
    np.testing.assert_allclose(step.relax, [1.0, 1.0], rtol=1e-8)
    np.testing.assert_allclose(step.x, x_r - (b @ x_r) / (b @ w) * w, rtol=1e-8, atol=1e-10)


def test_recovery_weights_are_the_inverse_metric_lengths_of_the_rows():
    """w_i = 1 / (sqrt(2 delta) sqrt(b_i' M^-1 b_i)) from a dense solve with M, 0 for a zero row. Catches
    a weight in M instead of M^-1 (the whitener applied the wrong way) or a missing sqrt(2 delta)."""
    from cmdp.solvers.driver import recovery_weights
    from cmdp.solvers.reduction import Metric

    rng = np.random.default_rng(3)
    M = spd_matrix(rng, 4, 50.0)
    B = rng.standard_normal((3, 4))
    B[1] = 0.0
    delta = 0.02
    expected = np.array([0.0 if not np.any(b) else 1.0 / (np.sqrt(2 * delta) * np.sqrt(b @ np.linalg.solve(M, b)))
                         for b in B])
    np.testing.assert_allclose(recovery_weights(B, Metric(4, M), delta), expected, rtol=1e-10)
    np.testing.assert_allclose(recovery_weights(B, Metric(4), delta),
                               [0.0 if not np.any(b) else 1 / (np.sqrt(2 * delta) * np.linalg.norm(b)) for b in B])


def test_pcpo_trust_multiplier_is_sqrt_q_over_2_delta():
    """PCPO's lam is the multiplier of the reward step's trust region, sqrt(g'H^-1 g / (2 delta)) with
    H^-1 g from a dense solve. Catches q computed with H g instead of H^-1 g (the anchors' slip)."""
    rng = np.random.default_rng(4)
    inst = cpo_instance(rng, 5, 30.0, "both-active-c-pos")
    problem = PCPOProblem(g=inst.g, b=inst.b, c=inst.c, delta=inst.delta, H=inst.H, metric="kl")
    step = run_pcpo(problem, registered()["analytic"])
    q = inst.g @ np.linalg.solve(inst.H, inst.g)
    assert step.ok and step.lam == pytest.approx(np.sqrt(q / (2 * inst.delta)), rel=1e-9)


def test_formulation_and_constraint_count_are_refused_with_the_alternatives():
    """A full-space formulation on an operator H, an unknown formulation and more constraints than a
    backend takes are refused, naming what works. Catches a backend silently handed a problem it cannot
    represent (the analytic dual given m = 2 would drop a constraint)."""
    from cmdp.solvers.registry import UnsupportedProblemError

    rng = np.random.default_rng(5)
    inst = cpo_instance(rng, 4, 10.0, "both-active-c-pos")
    operator = CPOProblem(g=inst.g, b=inst.b, c=inst.c, delta=inst.delta, H=lambda v: inst.H @ v,
                          Hinv_g=np.linalg.solve(inst.H, inst.g), Hinv_b=np.linalg.solve(inst.H, inst.b))
    with pytest.raises(UnsupportedProblemError, match="dense H"):
        run_cpo(operator, registered()["clarabel"], formulation="full")
    with pytest.raises(ValueError, match="formulation must be one of"):
        run_cpo(dense(inst), registered()["clarabel"], formulation="sparse")
    two = CPOProblem(g=inst.g, b=np.stack([inst.b, -inst.b]), c=np.array([inst.c, -1.0]), delta=inst.delta,
                     H=inst.H)
    with pytest.raises(UnsupportedProblemError, match=r"at most 1 .*backends that can: \['clarabel', 'cvxpy'\]"):
        run_cpo(two, registered()["analytic"])
