"""The numerical core fit and explain share: a least-squares solve by one of the fit's
Gauss–Newton solvers from a start, within a budget of steps; the stopping test those solvers
share; and the Gauss–Newton covariance of a solution, with an 8-bit target's rounding errors
as `_target`'s model has them."""

from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ._target import rounding_covariance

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


def last_accepted(state) -> optx.FunctionInfo:
    """What a solver's final state holds of the function at its last accepted point."""
    return (state.inner if isinstance(state, StationaryState) else state).f_info


class Solved(eqx.Module):
    """A solve's outcome: the unknowns `z` it ended at, the cost ½‖r‖² there, optimistix's
    `result`, the `steps` it took, and the `residuals` r and their `jacobian` J = ∂r/∂z at z,
    which the covariance takes."""

    z: Float[Array, " N"]
    cost: Float[Array, ""]
    result: optx.RESULTS
    steps: Int[Array, ""]
    residuals: Float[Array, " M"]
    jacobian: Float[Array, "M N"]


def solve(
    residuals: Callable, solver: optx.AbstractLeastSquaresSolver, z0, args=None, *, max_steps: int, fixed: bool = False
) -> Solved:
    """½‖r(z)‖² minimised from `z0` by `solver`, a Gauss–Newton solver of the fit's (by name in
    `_fit`'s `SOLVERS`), traced into the caller's program.

    **Arguments:**

    - `residuals`: r(z, args), the residuals as one array.
    - `solver`: the solver; its state holds the residuals and their Jacobian at its last
        accepted point, which is the solution.
    - `z0`: the start.
    - `args`: passed to `residuals`.
    - `max_steps`: the step budget.
    - `fixed`: take exactly `max_steps` steps of the solver (its `StopWhenStationary` test
        only after the last), in a fixed loop rather than optimistix's while loop: under `vmap`
        every solve runs as many steps as the longest anyway, and the fixed loop spares the
        test at every step and the loop's batched condition.

    **Returns:**

    A `Solved`. With `fixed`, its `result` is successful where the solver's own test or the
    stationary test holds at the end, else optimistix's max_steps reached.
    """
    residuals = _materialised(residuals)
    if not fixed:
        solution = optx.least_squares(residuals, solver, z0, args, max_steps=max_steps, throw=False)
        f_info, z, result, steps = last_accepted(solution.state), solution.value, solution.result, solution.stats
        return _solved(z, f_info, result, steps["num_steps"])
    inner = solver.solver if isinstance(solver, StopWhenStationary) else solver
    fn = eqx.filter_closure_convert(lambda z, args: (residuals(z, args), None), z0, args)
    tags: frozenset = frozenset()
    state = inner.init(fn, z0, args, {}, *fn.out_struct, tags)
    dynamic, static = eqx.partition(state, eqx.is_array)

    def step(carry, _):
        z, dynamic = carry
        z, state, _ = inner.step(fn, z, args, {}, eqx.combine(dynamic, static), tags)
        return (z, eqx.filter(state, eqx.is_array)), None

    (z, dynamic), _ = jax.lax.scan(step, (z0, dynamic), None, length=max_steps)
    state = eqx.combine(dynamic, static)
    done, result = inner.terminate(fn, z, args, {}, state, tags)
    if inner is not solver:
        done = done | stationary(state.f_info)
    result = optx.RESULTS.where(done, result, optx.RESULTS.nonlinear_max_steps_reached)
    return _solved(z, state.f_info, result, jnp.asarray(max_steps))


def _materialised(residuals: Callable) -> Callable:
    """`residuals` whose Jacobian J is made once where they are evaluated, by forward mode (a
    JVP per unknown, sharing one evaluation): the solver's every product with J (its step, its
    trust region's predicted decrease, the stationary test) is then a matrix product, not
    another pass of JVPs through the residuals."""

    @jax.custom_jvp
    def materialised(z, args):
        return residuals(z, args)

    @materialised.defjvp
    def _(primals, tangents):
        z, args = primals
        r, J = jax.vmap(lambda t: jax.jvp(lambda z: residuals(z, args), (z,), (t,)), out_axes=(None, 1))(
            jnp.eye(z.size, dtype=z.dtype)
        )
        return r, J @ tangents[0]

    return materialised


def _solved(z, f_info: optx.FunctionInfo.ResidualJac, result, steps) -> Solved:
    r = f_info.residual
    return Solved(z, 0.5 * jnp.sum(r * r), result, steps, r, f_info.jac.as_matrix())


class Covariance(NamedTuple):
    """The unknowns' Gauss–Newton `covariance`, and the `inverse` (JᵀJ)⁺ and `pseudo_inverse`
    J⁺ = (JᵀJ)⁺Jᵀ it is made of."""

    covariance: np.ndarray
    inverse: np.ndarray
    pseudo_inverse: np.ndarray


def covariance(
    jacobian: Float[np.ndarray, "M N"],
    variance: float,
    rounding: tuple[np.ndarray, np.ndarray, float] | None = None,
    *,
    rcond: float = 1e-12,
    floor: bool = False,
) -> Covariance:
    """Σ = σ²·(JᵀJ)⁺ + J⁺·C·J⁺ᵀ, on the host in float64.

    The first term is independent noise of `variance` σ² in each residual. The second is the
    rounding of an 8-bit target, whose errors e are not white noise but a function of the true
    values: C = Cov(e) is `_target.rounding_covariance`'s, and the unknowns move by J⁺e.

    **Arguments:**

    - `jacobian`: J = ∂r/∂z at the solution.
    - `variance`: σ², the noise beyond the rounding's own.
    - `rounding`: each residual's phase (its value in 8-bit steps), its step q in the residuals'
        units and the noise in steps, as `_target.rounding_errors` gives them; None where the
        target is not 8-bit.
    - `rcond`: JᵀJ's eigenvalues under this fraction of the largest are dropped from (JᵀJ)⁺,
        as `np.linalg.pinv` drops them; with `floor`, raised to it instead, so that a direction
        the residuals hardly see has a large variance rather than none.
    """
    information = jacobian.T @ jacobian
    if floor:
        w, V = np.linalg.eigh(information)
        inverse = (V / np.maximum(w, rcond * np.max(w, initial=0.0) + 1e-30)) @ V.T
    else:
        inverse = np.linalg.pinv(information, rcond=rcond, hermitian=True)
    pseudo_inverse = inverse @ jacobian.T
    sigma = variance * inverse
    if rounding is not None:
        sigma = sigma + rounding_covariance(pseudo_inverse, *rounding)
    return Covariance(sigma, inverse, pseudo_inverse)


def sums(labels: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The sum of `rows` (M, N) over each label (M,): (labels.max() + 1, N)."""
    return np.stack([np.bincount(labels, weights=column, minlength=labels.max() + 1) for column in rows.T], axis=1)
