"""One exception hierarchy: every error class cmdp (and analysis/) defines sits under cmdp.errors.CmdpError, keeps
the built-in exception it used to be, and the library's raise sites for bad input and failed runs use them."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import analysis
import cmdp
from cmdp import errors
from cmdp.errors import BadInputError, CmdpError, NonFiniteError, ResultsError, RunError, SolverError

# Modules that are entry points rather than libraries: importing them runs the command line.
ENTRY_POINTS = {"cmdp.__main__"}


def defined_exception_classes() -> dict[str, type[BaseException]]:
    """Every exception class defined (not imported) in a module of cmdp/ or analysis/, by qualified name."""
    found: dict[str, type[BaseException]] = {}
    for package in (cmdp, analysis):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if info.name in ENTRY_POINTS:
                continue
            module = importlib.import_module(info.name)
            for name, value in vars(module).items():
                if (inspect.isclass(value) and issubclass(value, BaseException)
                        and value.__module__ == module.__name__):
                    found[f"{module.__name__}.{name}"] = value
    return found


def test_every_error_class_of_the_library_is_a_cmdp_error():
    """Catches an error class added anywhere in cmdp/ or analysis/ (a module-local ``class FooError(ValueError)``)
    that ``except CmdpError`` would miss. The walk must find the known classes, or it proves nothing."""
    found = defined_exception_classes()
    assert {"cmdp.errors.BadInputError", "cmdp.errors.NonFiniteError", "cmdp.distributed.PeerFailure"} <= set(found)
    outside = sorted(name for name, cls in found.items() if not issubclass(cls, CmdpError))
    assert outside == []


def test_each_public_error_keeps_its_built_in_base():
    """Code written against the built-in exceptions (``except ValueError``, ``except FloatingPointError``) still
    catches the library's errors; a class re-based onto CmdpError alone fails here."""
    public = {name: cls for name, cls in vars(errors).items() if inspect.isclass(cls) and issubclass(cls, Exception)}
    assert set(public) >= {"CmdpError", "BadInputError", "UnsafeCheckpointError", "SolverError",
                           "UnknownBackendError", "UnsupportedProblemError", "CMDPInfeasibleError", "ResultsError",
                           "RunError", "NonFiniteError"}
    for name, cls in public.items():
        assert issubclass(cls, CmdpError), name
    for cls in (BadInputError, SolverError, ResultsError):
        assert issubclass(cls, ValueError)
    assert issubclass(RunError, RuntimeError)
    assert issubclass(NonFiniteError, RunError) and issubclass(NonFiniteError, FloatingPointError)
    from cmdp.distributed import PeerFailure
    assert issubclass(PeerFailure, RuntimeError)


def test_bad_arguments_and_non_finite_numbers_raise_the_library_errors():
    """The raise sites moved onto the hierarchy: a multiplier's bad settings, an unknown cost form, a bad Fisher
    damping, a non-finite cost from the environment. A site still raising a bare ValueError or
    FloatingPointError fails the CmdpError check."""
    from cmdp.batch import EpisodeStats
    from cmdp.envs import step_costs
    from cmdp.solvers.multipliers import CappedMultiplier, make_multiplier
    from cmdp.surrogates.units import constraint_value

    with pytest.raises(BadInputError, match="unknown multiplier kind 'sgd'"):
        make_multiplier("sgd")
    with pytest.raises(BadInputError, match="upper must be > 0"):
        CappedMultiplier(0.0, 0.1, 0.0)
    episodes = EpisodeStats(ret=1.0, cost=2.0, length=10.0, discounted_cost=1.5, count=1)
    with pytest.raises(BadInputError, match="unknown cost form 'episodic'; valid: undiscounted, discounted"):
        constraint_value(episodes, 1.0, "episodic", 0.99)
    with pytest.raises(NonFiniteError, match="non-finite cost 'cost'") as info:
        step_costs({"cost": np.array([0.0, np.nan])}, np.zeros(2, dtype=bool))
    assert isinstance(info.value, FloatingPointError) and isinstance(info.value, CmdpError)


def test_the_library_raises_no_bare_built_in_errors():
    """A `raise ValueError(...)` (or RuntimeError / FloatingPointError) added to cmdp/ escapes `except
    CmdpError`, which the command line and users rely on to tell the library's refusals from bugs: every raise
    in cmdp/ goes through a class of cmdp.errors (TypeError stays for programming errors)."""
    import re
    from pathlib import Path

    bare = re.compile(r"\braise (ValueError|RuntimeError|FloatingPointError)\(")
    found = [f"{path}:{n}" for path in sorted(Path(cmdp.__file__).parent.rglob("*.py"))
             for n, line in enumerate(path.read_text().splitlines(), 1) if bare.search(line)]
    assert found == []
