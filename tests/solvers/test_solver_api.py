"""Problem validation, the backend registry, failure reporting and verify()."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _solver_cases import DELTA, cpo_instance

import cmdp.solvers as solvers
from cmdp.solvers import (
    CPOProblem,
    PCPOProblem,
    UnknownBackendError,
    UnsupportedProblemError,
    available_backends,
    registry,
    solve,
    verify,
)
from cmdp.solvers.registry import Backend, Primitive


def _ok_args(n: int = 3) -> dict:
    return {"g": np.ones(n), "b": np.arange(n, dtype=float), "c": -0.1, "delta": DELTA}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"g": np.ones((2, 2))}, "g must be a non-empty 1-D array"),
        ({"g": [1.0, np.nan, 0.0]}, "g has a non-finite entry at index"),
        ({"b": np.ones(4)}, "b has 4 columns but g has n = 3"),
        ({"b": np.ones((2, 2, 3))}, "b must have shape"),
        ({"b": [1.0, np.inf, 0.0]}, "b has a non-finite entry"),
        ({"b": np.ones((2, 3)), "c": 0.0}, r"c must be a scalar .* shape \(2,\)"),
        ({"b": np.ones((2, 3)), "c": [0.0, 1.0, 2.0]}, r"shape \(2,\)"),
        ({"c": np.nan}, "c has a non-finite entry"),
        ({"delta": 0.0}, "delta must be a finite number > 0"),
        ({"delta": -1.0}, "delta must be"),
        ({"H": np.eye(4)}, r"H must be a dense \(3, 3\) array"),
        ({"H": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, "H must be symmetric"),
        ({"H": -np.eye(3)}, "H must be positive definite"),
        ({"H": np.diag([1.0, np.nan, 1.0])}, "H has a non-finite entry"),
        ({"H": lambda v: v}, "H is a callable, so Hinv_g and Hinv_b"),
        ({"H": lambda v: v, "Hinv_g": np.ones(3), "Hinv_b": np.ones(2)}, "Hinv_b must have the shape of b"),
        ({"H": lambda v: v, "Hinv_g": np.ones(2), "Hinv_b": np.ones(3)}, r"Hinv_g must have shape \(3,\)"),
        ({"H": lambda v: v, "Hinv_g": -np.ones(3), "Hinv_b": np.ones(3)}, "g . Hinv_g .* < 0"),
        ({"Hinv_g": np.ones(3)}, "give both Hinv_g and Hinv_b"),
    ],
)
def test_bad_problem_data_is_refused_with_a_clear_message(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CPOProblem(**{**_ok_args(), **change})


def test_bad_pcpo_metric() -> None:
    with pytest.raises(ValueError, match=r"metric must be one of \('kl', 'l2'\), got 'kL'"):
        PCPOProblem(**_ok_args(), metric="kL")


def test_shapes_of_the_answer() -> None:
    one = solve(CPOProblem(**_ok_args()))
    assert isinstance(one.nu, float) and isinstance(one.cost_constraint, float) and one.x.shape == (3,)
    several = solve(CPOProblem(np.ones(3), np.eye(3)[:2], [-0.1, -0.2], DELTA), backend="clarabel")
    assert several.nu.shape == (2,) and several.cost_constraint.shape == (2,)
    # b given as a (1, n) matrix is one constraint too: nu is a float
    assert isinstance(solve(CPOProblem(np.ones(3), np.ones((1, 3)), [-0.1], DELTA)).nu, float)


def test_solution_fields_are_computed_from_x() -> None:
    inst = cpo_instance(np.random.default_rng(0), 5, 10.0, "both-active-c-pos", 0.5)
    sol = solve(CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H), backend="clarabel")
    assert sol.objective == pytest.approx(inst.g @ sol.x, rel=1e-12)
    assert sol.cost_constraint == pytest.approx(inst.b @ sol.x + inst.c, abs=1e-15)
    assert sol.trust_constraint == pytest.approx(0.5 * sol.x @ inst.H @ sol.x - DELTA, abs=1e-15)
    assert sol.backend == "clarabel" and sol.formulation == "full" and sol.solve_time > 0


def test_identity_metric_when_H_is_none() -> None:
    g, b = np.array([1.0, 2.0]), np.array([0.0, 1.0])
    sol = solve(CPOProblem(g, b, -1.0, DELTA))  # far from the constraint: x = sqrt(2 delta) g / |g|
    np.testing.assert_allclose(sol.x, np.sqrt(2 * DELTA) * g / np.linalg.norm(g), rtol=1e-14)


def test_available_backends() -> None:
    assert available_backends() == ["analytic", "clarabel", "cvxpy", "osqp", "qpsolvers"]
    assert available_backends(CPOProblem) == available_backends("cpo") == ["analytic", "clarabel", "cvxpy"]
    assert available_backends(PCPOProblem) == ["analytic", "clarabel", "cvxpy", "osqp", "qpsolvers"]
    with pytest.raises(ValueError, match="problem_type must be"):
        available_backends("lp")


def test_unknown_backend_lists_those_that_can() -> None:
    with pytest.raises(UnknownBackendError, match=r"'gurobi'.*\['analytic', 'clarabel', 'cvxpy'\]"):
        solve(CPOProblem(**_ok_args()), backend="gurobi")
    with pytest.raises(TypeError, match="CPOProblem or a PCPOProblem"):
        solve({"g": 1}, backend="analytic")


def test_bad_formulation_and_options() -> None:
    p = CPOProblem(**_ok_args())
    with pytest.raises(ValueError, match=r"formulation must be one of \('auto', 'full', 'reduced'\)"):
        solve(p, formulation="dense")
    with pytest.raises(UnsupportedProblemError, match="no full-space formulation"):
        solve(p, backend="analytic", formulation="full")
    operator = CPOProblem(**_ok_args(), H=lambda v: v, Hinv_g=np.ones(3), Hinv_b=np.arange(3.0))
    with pytest.raises(UnsupportedProblemError, match="needs a dense H"):
        solve(operator, backend="clarabel", formulation="full")
    with pytest.raises(ValueError, match="unknown Clarabel setting 'tolerance'"):
        solve(p, backend="clarabel", tolerance=1e-3)
    with pytest.raises(ValueError, match="analytic backend takes no solver options"):
        solve(p, backend="analytic", tol=1)
    with pytest.raises(ValueError, match="unknown cvxpy solver 'NOPE'"):
        solve(p, backend="cvxpy", solver="nope")
    with pytest.raises(ValueError, match="unknown qpsolvers solver 'nope'"):
        solve(PCPOProblem(**_ok_args()), backend="qpsolvers", solver="nope")


def test_a_missing_solver_package_leaves_the_others_working(monkeypatch) -> None:
    """One registration path: a backend module that fails to import is recorded, not fatal."""
    monkeypatch.setitem(registry.BACKEND_MODULES, "ghost", "ghost_backend_that_does_not_exist_")
    monkeypatch.setattr(registry, "_loaded", False)
    monkeypatch.setattr(registry, "_UNAVAILABLE", {})
    assert "ghost" in registry.unavailable() and "No module named" in registry.unavailable()["ghost"]
    assert "ghost" not in available_backends()
    with pytest.raises(UnknownBackendError, match="'ghost' \\(not installed: No module named"):
        solve(CPOProblem(**_ok_args()), backend="ghost")
    assert solve(CPOProblem(**_ok_args()), backend="clarabel").ok


@pytest.mark.parametrize(
    ("backend", "options"),
    [
        ("clarabel", {"max_iter": 1}),
        ("cvxpy", {"solver": "SCS", "max_iters": 1}),
    ],
)
def test_a_failed_cpo_solve_reports_its_status_and_no_step(backend: str, options: dict) -> None:
    inst = cpo_instance(np.random.default_rng(1), 6, 10.0, "both-active-c-pos", 0.5)
    sol = solve(CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H), backend=backend, polish=False, **options)
    assert not sol.ok and sol.case == "failed"
    assert np.all(np.isnan(sol.x)) and math.isnan(sol.lam) and math.isnan(sol.kkt_residual)
    assert sol.status  # the backend's own words


@pytest.mark.parametrize(
    ("backend", "options"), [("osqp", {"max_iter": 1, "polishing": False}), ("clarabel", {"max_iter": 1})]
)
def test_a_failed_projection_reports_its_status(backend: str, options: dict) -> None:
    rng = np.random.default_rng(2)
    g, b = rng.normal(size=5), rng.normal(size=5)
    sol = solve(PCPOProblem(g, b, 1.0, DELTA), backend=backend, polish=False, **options)
    assert not sol.ok and np.all(np.isnan(sol.x)) and sol.status


def test_polishing_certifies_or_reports() -> None:
    """A stalled solve is polished only when the KKT check passes, so ok always means a certified step."""
    inst = cpo_instance(np.random.default_rng(1), 6, 10.0, "both-active-c-pos", 0.5)
    p = CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H)
    exact = solve(p, backend="analytic")
    for iters in (1, 3, 6, 10):
        sol = solve(p, backend="clarabel", max_iter=iters)
        certified = sol.status.endswith("; polished") or sol.status.split(": ")[-1] == "Solved"
        assert sol.ok == certified, sol.status
        if sol.ok:
            np.testing.assert_allclose(sol.x, exact.x, rtol=1e-8)


def test_verify_reports_disagreements() -> None:
    inst = cpo_instance(np.random.default_rng(3), 8, 100.0, "both-active-c-pos", 0.5)
    p = CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H)
    report = verify(p)
    assert report.reference == "cvxpy" and set(report.per_backend) == {"analytic", "clarabel"}
    assert report.all_ok and report.cases_agree
    assert report.max_disagreement <= 1e-8
    assert report.x_disagreement <= report.max_disagreement
    assert set(report.solutions) == {"cvxpy", "analytic", "clarabel"}
    several = verify(CPOProblem(np.ones(3), np.eye(3)[:2], [0.0, 0.0], DELTA))
    assert "analytic" not in several.per_backend  # it cannot take m = 2, so the default leaves it out


class _WrongBackend(Backend):
    """A backend that returns a plausible but wrong step (half the right one)."""

    name = "wrong"
    problems = ("cpo",)
    supports_full = False

    def trust_region_lp(self, coords, **options) -> Primitive:
        right = registry.registered()["analytic"].trust_region_lp(coords)
        return Primitive(0.5 * right.y, right.lam, right.nu, "made up", ok=True)


def test_verify_catches_a_wrong_backend(monkeypatch) -> None:
    monkeypatch.setitem(registry._REGISTRY, "wrong", _WrongBackend())
    inst = cpo_instance(np.random.default_rng(4), 8, 100.0, "both-active-c-pos", 0.5)
    report = verify(CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H), backends=["wrong", "analytic"])
    assert report.worst_backend == "wrong"
    assert report.per_backend["wrong"].x == pytest.approx(0.5, rel=1e-6)
    assert report.per_backend["analytic"].largest <= 1e-8
    # the wrong step also fails its own KKT check
    assert report.solutions["wrong"].kkt_residual > 0.1


def test_public_exports() -> None:
    for name in (
        "CPOProblem",
        "PCPOProblem",
        "Solution",
        "solve",
        "verify",
        "available_backends",
        "conjugate_gradient",
        "solve_cmdp_lp",
        "evaluate_policy",
        "ProjectedGradientMultiplier",
        "AdamMultiplier",
        "PIDMultiplier",
        "make_multiplier",
    ):
        assert hasattr(solvers, name), name


def test_solvers_do_not_import_torch() -> None:
    """cmdp.solvers is numpy/scipy only: importing it (and solving) must not pull in torch."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; import cmdp.solvers as s; "
        "s.solve(s.CPOProblem(np.ones(2), np.ones(2), 0.0, 0.01), backend='clarabel'); "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'gymnasium') "
        "or m.startswith(('cmdp.policies', 'cmdp.algorithms', 'tasks'))]; print(bad); assert not bad"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


class _LiarBackend(Backend):
    """Claims every CPO problem infeasible; its recovery is Clarabel's."""

    name = "liar"
    problems = ("cpo",)

    def trust_region_lp(self, coords, **options) -> Primitive:
        return Primitive(np.zeros(coords.g.size), 0.0, np.zeros(coords.c.size), "claims infeasible", True, True)

    def trust_region_recovery(self, B, c, delta, metric, **options) -> Primitive:
        return registry.registered()["clarabel"].trust_region_recovery(B, c, delta, metric)


def test_a_false_infeasibility_claim_is_caught(monkeypatch) -> None:
    """A feasible problem (here the trust region is mostly feasible) cannot come back as "infeasible":
    the recovery point lies strictly inside every constraint, which contradicts the claim."""
    monkeypatch.setitem(registry._REGISTRY, "liar", _LiarBackend())
    inst = cpo_instance(np.random.default_rng(5), 6, 10.0, "whole-region-feasible", 0.5)
    sol = solve(CPOProblem(inst.g, inst.b, inst.c, inst.delta, inst.H), backend="liar")
    assert not sol.ok and "infeasibility not confirmed" in sol.status
