"""The least-squares solvers a fit may use, by name, and the stopping test the Gauss–Newton
ones share."""

import functools
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, Bool, Float

# A solve is stationary when a full Gauss–Newton step δ = J⁺r would lower the cost ½‖r‖² by no
# more than this fraction of ½σ̂²: δ is then 1/100 of a standard error long (in the metric of
# the covariance σ̂²(JᵀJ)⁻¹).
STATIONARY = 1e-4


def least_decrease(cost, residuals: int, unknowns: int):
    """The decrease of the cost ½‖r‖² below which a step is not worth taking: STATIONARY·½σ̂²,
    σ̂² = ‖r‖²/(m − n) the residuals' variance."""
    return STATIONARY * cost / max(residuals - unknowns, 1)


class StationaryState(eqx.Module):
    """The wrapped solver's state, whether its last accepted point is stationary, and (when the
    solver records them) the cost at the last accepted point before each step."""

    inner: Any
    stationary: Bool[Array, ""]
    costs: Float[Array, " steps"]


class StopWhenStationary(optx.AbstractLeastSquaresSolver):
    """`solver` (a Gauss–Newton solver: LM, dogleg, Gauss–Newton) that also stops, successful,
    once it is stationary at its last accepted point: once a full Gauss–Newton step would lower
    the cost by ½‖J J⁺ r‖² ≤ `least_decrease`. optimistix's own test needs an accepted step that
    changes y and the residuals by less than rtol and atol. On noisy targets, where the residuals
    stay large, a float32 solve may not get there before max_steps: near the optimum every step
    is rejected, as the cost's rounding exceeds what the step gains (optimistix issue #195).
    On noise-free targets optimistix's test ends the solve, not this one: the float32 rounding
    left in the residuals there is not noise about an optimum that a Gauss–Newton step sees."""

    solver: optx.AbstractLeastSquaresSolver
    record: int = eqx.field(static=True, default=0)  # steps whose costs the state keeps (`keeping_costs`)

    @property
    def rtol(self) -> float:
        return self.solver.rtol

    @property
    def atol(self) -> float:
        return self.solver.atol

    @property
    def norm(self):
        return self.solver.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        inner = self.solver.init(fn, y, args, options, f_struct, aux_struct, tags)
        return StationaryState(inner, jnp.array(False), jnp.full(self.record, jnp.nan))

    def step(self, fn, y, args, options, state, tags):
        costs = state.costs
        if self.record:  # the cost optimistix's verbose hook reports at this step: its last accepted point's
            cost = 0.5 * jnp.sum(state.inner.f_info.residual**2)
            costs = costs.at[state.inner.num_steps].set(cost, mode="drop")
        # tested here, not in `terminate`, which optimistix also calls (and compiles) before the loop
        y, inner, aux = self.solver.step(fn, y, args, options, state.inner, tags)
        return y, StationaryState(inner, stationary(inner.f_info), costs), aux

    def terminate(self, fn, y, args, options, state, tags):
        done, result = self.solver.terminate(fn, y, args, options, state.inner, tags)
        return done | state.stationary, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.solver.postprocess(fn, y, aux, args, options, state.inner, tags, result)


def stationary(f_info: optx.FunctionInfo.ResidualJac):
    """The test above. ½‖J J⁺ r‖² is half the squared length of r's projection on the range of
    J, here Σⱼ(qⱼ·r)² over an orthonormal basis qⱼ of J's columns made by Gram–Schmidt twice
    over (stable to float32's resolution): from J itself, not JᵀJ, so that weakly determined
    directions, whose JᵀJ eigenvalues float32 cannot resolve, still count. Matrix products only:
    XLA on CPU runs a LAPACK factorisation of a batch on its own thread pool, and two of them at
    once, this and the solver's own, wait on each other when they fill the pool."""
    r, J = f_info.residual, f_info.jac.as_matrix()
    basis = []
    for column in J.T:
        length = jnp.sqrt(column @ column)
        v = column / jnp.where(length > 0, length, 1.0)
        for _ in range(2):
            for q in basis:
                v = v - (q @ v) * q
        remaining = jnp.sqrt(v @ v)
        independent = remaining > len(J.T) * jnp.finfo(J.dtype).eps
        basis.append(jnp.where(independent, v / jnp.where(independent, remaining, 1.0), 0.0))
    predicted = 0.5 * sum((q @ r) ** 2 for q in basis)
    return predicted <= least_decrease(0.5 * (r @ r), *J.shape)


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


def last_accepted(state) -> optx.FunctionInfo:
    """What a solver's final state holds of the function at its last accepted point."""
    return (state.inner if isinstance(state, StationaryState) else state).f_info
