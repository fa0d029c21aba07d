"""The least-squares solvers a fit may use, by name (the stopping test the Gauss–Newton ones
share is the numerical core's, `_least_squares`)."""

import functools
from typing import Any

import lineax as lx
import optimistix as optx

from .._least_squares import (
    STATIONARY as STATIONARY,
    StopWhenStationary as StopWhenStationary,
    last_accepted as last_accepted,
    least_decrease as least_decrease,
    stationary as stationary,
)


def keeping_costs(solver, steps: int):
    """`solver` keeping in its state the cost before each of its first `steps` steps, which a
    compiled program returns with no call back to Python (so that JAX's persistent cache may keep
    it); None for a solver that is not `StopWhenStationary`'s."""
    return StopWhenStationary(solver.solver, steps) if isinstance(solver, StopWhenStationary) else None


def _stopping(solver):
    return lambda **options: StopWhenStationary(solver(**options))


# Dogleg's and Gauss–Newton's undamped step is the minimum-norm J⁺r (by SVD): J has zero columns
# for the values only a search moves (a spot cutoff, an axis held) and near-zero ones for values
# entangled with others, where optimistix's default QR divides by zero.
_MINIMUM_NORM = lx.AutoLinearSolver(well_posed=False)
SOLVERS: dict[str, Any] = {
    "lm": _stopping(optx.LevenbergMarquardt),
    "dogleg": _stopping(functools.partial(optx.Dogleg, linear_solver=_MINIMUM_NORM)),
    "gauss-newton": _stopping(functools.partial(optx.GaussNewton, linear_solver=_MINIMUM_NORM)),
    "bfgs": optx.BFGS,
}


def solver_name(solver) -> str:
    """The optimistix solver's class name, through the stopping test."""
    return type(solver.solver if isinstance(solver, StopWhenStationary) else solver).__name__
