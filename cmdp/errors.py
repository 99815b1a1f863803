"""The errors cmdp raises on purpose, under one base class, :class:`CmdpError`.

    CmdpError
    ├── BadInputError            a user-supplied value is invalid (the command line exits with code 2)
    │   └── UnsafeCheckpointError    a checkpoint holds objects that could run code when loaded
    ├── SolverError              a convex subproblem or its backend (cmdp.solvers)
    │   ├── SolverRunError           a solver ran and gave no usable answer (RuntimeError too)
    │   ├── UnknownBackendError      the backend name is unknown or its package is missing
    │   ├── UnsupportedProblemError  the backend cannot take this problem
    │   └── CMDPInfeasibleError      no policy of a finite CMDP meets its cost limit
    ├── ResultsError             a results path holds no readable runs (analysis)
    ├── RunError                 a training run failed: a run it started did not finish (RuntimeError)
    │   └── NonFiniteError           non-finite rewards, costs or parameters (FloatingPointError too)
    └── PeerFailure              another torch.distributed process died or did not answer (RuntimeError;
                                 cmdp.distributed)

Each keeps the built-in exception it used to be (``ValueError``; ``RuntimeError`` for RunError and PeerFailure;
``FloatingPointError`` for NonFiniteError) as a second base, so code written against the built-in exceptions
still catches them. This module imports nothing, so
every part (the numpy-only solvers, the analysis) can use it.
"""

from __future__ import annotations


class CmdpError(Exception):
    """Base of every error cmdp raises on purpose (``except CmdpError`` catches them all)."""


class BadInputError(CmdpError, ValueError):
    """A user-supplied value is invalid. The message names the bad value and the valid ones (exit code 2)."""


class UnsafeCheckpointError(BadInputError):
    """A checkpoint that ``torch.load(..., weights_only=True)`` refuses: it holds pickled objects beyond
    tensors, plain containers, numbers and strings, so loading it could execute code."""


class SolverError(CmdpError, ValueError):
    """Base of the solver errors (:mod:`cmdp.solvers`)."""


class SolverRunError(SolverError, RuntimeError):
    """A solver ran and gave no usable answer (e.g. the tabular LP not solved, cvxpy leaving a variable empty);
    also a RuntimeError, as these were before the hierarchy."""


class UnknownBackendError(SolverError):
    """The backend name is not known or its package is not installed."""


class UnsupportedProblemError(SolverError):
    """The backend cannot take this problem (type, number of constraints or formulation)."""


class CMDPInfeasibleError(SolverError):
    """No policy of a finite CMDP meets the cost limit; the message gives the least achievable cost."""


class ResultsError(CmdpError, ValueError):
    """A results path that holds no readable runs, or a table that lacks the columns an analysis needs."""


class RunError(CmdpError, RuntimeError):
    """A training run failed: one that a benchmark or an estimate started did not finish, or it diverged."""


class NonFiniteError(RunError, FloatingPointError):
    """An environment returned a non-finite reward or cost, or an update produced non-finite parameters; the
    message names the step or epoch."""


def choice_error(what: str, value: object, valid: list[str] | tuple[str, ...]) -> BadInputError:
    """Build the standard 'unknown X' error: names the bad value and lists the valid ones."""
    return BadInputError(f"unknown {what} {value!r}; valid: {', '.join(sorted(valid))}")
