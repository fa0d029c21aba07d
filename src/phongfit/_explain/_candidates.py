"""The candidate groups' problems, solved all at once in one compiled program by the fit's
Levenberg–Marquardt with a fixed step budget, and their values' standard errors from the fit's
Gauss–Newton covariance."""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .. import _programs
from .._compile import PROGRAMS, structure
from .._fit import SOLVERS, FitOptions
from .._image import prepare
from .._least_squares import covariance, solve
from .._params import ImageModel, flatten
from .._scene import Scene
from .._state import to_jax
from .._target import QUANTUM, decoded, decoded_slope, rounding_errors, rounding_variance
from ._groups import SMALL, Group, Layout

# The damped step solved by the normal equations, (JᵀJ + λI)δ = Jᵀr by Cholesky, rather than by the
# fit's QR of [J; √λI]: a group's Jacobian is tall (a residual per pixel and channel, a few
# unknowns), where the QR of every group at every step costs several times the whole solve.
NORMAL_EQUATIONS = lx.Normal(lx.Cholesky())
# Within a fixed budget, a trust region that accepts any real decrease and widens on a model half
# right, rather than only on one 99% right: a group gets as far as its steps take it.
EAGER = optx.ClassicalTrustRegion(high_cutoff=0.5, low_cutoff=1e-4, high_constant=4.0)
# JᵀJ's eigenvalues, each unknown scaled to move its values by one unit, are floored at this of the largest
FLOOR = 1e-6


class Target(NamedTuple):
    """The target's (H, W, 3) values as its file or array holds them, how they are encoded,
    and whether they are 8-bit."""

    held: np.ndarray
    encoding: str
    eight_bit: bool


class Candidates(eqx.Module):
    """Every group's solve as vmapped problems: group g moves the unknowns z = z_g + S_g·δ,
    S_g selecting its coordinates of the union of all groups' unknowns. `batches` holds
    (z_g, S_g, uses_g) stacked for groups of up to `SMALL` unknowns and for the rest, each
    padded with zero columns to its batch's largest size (the damping leaves their δ at 0): one
    vmap over all groups would pay the largest group's Jacobian columns for each. Paths outside
    the group (`uses` false) keep the scene's `values` exactly: a decoded start would not (a
    colour of 0 decodes to 5e-3). The residuals are the RGB differences at the covered
    `pixels`, times `weights` (0 leaves a residual out)."""

    model: ImageModel
    target: Float[Array, "P 3"]
    pixels: Int[Array, " P"]
    weights: Float[Array, "P 3"]
    values: tuple[Array, ...]
    batches: tuple[tuple[Float[Array, "G n"], Float[Array, "G n K"], Bool[Array, "G F"]], ...]

    def residuals(self, z0, selection, uses, delta):
        decoded = flatten(self.model.parameters)[1](z0 + selection @ delta)
        params = {
            p.path: jnp.where(use, decoded[p.path], value)
            for p, use, value in zip(self.model.parameters, uses, self.values)
        }
        render = self.model(params).reshape(-1, 4)[self.pixels, :3]
        return (self.weights * (render - self.target)).ravel()

    def values_jacobian(self, z0, selection, delta):
        """D = ∂values/∂δ at δ: every path's decoded value, in order, flattened."""
        decode = flatten(self.model.parameters)[1]
        flat = lambda d: jnp.concatenate([jnp.ravel(v) for v in decode(z0 + selection @ d).values()])  # noqa: E731
        return jax.jacfwd(flat)(delta)


class Solutions(NamedTuple):
    """The groups' solves, in the layout's order: the unknowns, the cost ½Σr², whether the solve
    converged, each value component's variance; and the cost at the scene's values, the count
    of residuals compared and the rounding variance that floors σ̂²."""

    zs: np.ndarray
    costs: np.ndarray
    converged: np.ndarray
    variances: np.ndarray
    start_cost: float
    residuals: int
    floor: float


def solved(scene: Scene, layout: Layout, image: Target, mask, steps: int) -> Solutions:
    """The layout's groups solved in one compiled program, `steps` solver steps each."""
    candidates, floor, rounding = _candidates(scene, layout, image, mask)
    compiled, dynamic = _compiled(candidates, steps)
    zs, costs, converged, residuals, jacobians, Ds, start_cost = jax.block_until_ready(compiled(dynamic))
    m = int(np.sum(np.asarray(candidates.weights)))
    costs = np.asarray(costs, np.float64)
    residuals = np.asarray(residuals, np.float64)
    jacobians, Ds = ([x for batch in parts for x in np.asarray(batch)] for parts in (jacobians, Ds))
    variances = [
        _variances(J, D, max(2 * cost / max(m, 1), floor), rounding, r)
        for J, D, cost, r in zip(jacobians, Ds, costs, residuals)
    ]
    return Solutions(np.asarray(zs), costs, np.asarray(converged), np.array(variances), float(start_cost), m, floor)


def _variances(J: np.ndarray, D: np.ndarray, s2: float, rounding, r: np.ndarray) -> np.ndarray:
    """The variance of each value component at the solution: diag(D·Σ·Dᵀ), Σ the fit's
    Gauss–Newton covariance of δ for residuals r of variance s² (`explain`'s σ̂²) and the
    target's 8-bit rounding (`rounding`: the held values and steps, or None), J = ∂r/∂δ,
    D = ∂values/∂δ. Each unknown is first scaled to move its values
    by one unit (D's column norms), and JᵀJ's eigenvalues are floored there at `FLOOR` of the
    largest: a value the image hardly sees (a shininess whose lobe is gone, a colour near 0,
    where its transform flattens) has a large variance, as it should, not one shrunk by the
    flat transform or infinite."""
    D = np.asarray(D, np.float64)
    unit = 1 / np.maximum(np.linalg.norm(D, axis=0), 1e-30)
    noise, rounded = (s2, None) if rounding is None else rounding_errors(*rounding, r, s2)
    sigma = covariance(np.asarray(J, np.float64) * unit, noise, rounded, rcond=FLOOR, floor=True).covariance
    D = D * unit
    return np.einsum("ij,jk,ik->i", D, sigma, D)


def _compiled(candidates: Candidates, steps: int):
    """The program solving all groups, compiled once per structure (scene layout, groups,
    shapes): scenes that differ only in values re-use it. Returns each group's unknowns, cost,
    whether it converged (the fit's stationary test, or its tolerances, met after the last
    step), the residuals' and the values' Jacobians by δ, and the cost at the scene's values."""
    dynamic, key = structure(candidates)
    static, key = key[0], ("explain", key, steps)
    options = FitOptions()
    lm = SOLVERS["lm"](rtol=options.rtol, atol=options.atol, linear_solver=NORMAL_EQUATIONS)
    solver = eqx.tree_at(lambda s: s.solver.search, lm, EAGER)

    def build():
        def solve_all(dynamic):
            c = eqx.combine(dynamic, static)

            def one(z0, selection, uses):
                residuals = lambda delta, _: c.residuals(z0, selection, uses, delta)  # noqa: E731
                delta0 = jnp.zeros(selection.shape[1], z0.dtype)
                s = solve(residuals, solver, delta0, max_steps=steps, fixed=True)
                ok = s.result == optx.RESULTS.successful
                return z0 + selection @ s.z, s.cost, ok, s.residuals, s.jacobian, c.values_jacobian(z0, selection, s.z)

            z0, selection, uses = c.batches[0][0][0], c.batches[0][1][0], c.batches[0][2][0]
            r0 = c.residuals(z0, selection, jnp.zeros_like(uses), jnp.zeros_like(selection[0]))
            solved = [jax.vmap(one)(*batch) for batch in c.batches]
            zs, costs, ok, residuals = (jnp.concatenate(parts) for parts in list(zip(*solved))[:4])
            return zs, costs, ok, residuals, [b[4] for b in solved], [b[5] for b in solved], 0.5 * jnp.sum(r0 * r0)

        return _programs.compiled(key, solve_all, (dynamic,))

    return PROGRAMS.get(key, build), dynamic


def _candidates(scene: Scene, layout: Layout, image: Target, mask):
    """Every group's problem, in batches of small and large groups (see `Candidates`); the mean
    variance 8-bit rounding adds to the compared residuals (q²/12, q = 1/255, for a linear
    target; in sRGB it follows the curve's slope); and on an 8-bit target each residual's held
    value with its rounding step in the compared units (0 where the pixel is not kept), as the
    fit's covariance takes them (None on a float target)."""
    model = ImageModel(prepare(scene), to_jax(scene.lighting), layout.parameters)
    covered = model.renderer.covered().reshape(-1)
    pixels = np.flatnonzero(covered)
    keep = covered if mask is None else covered & np.asarray(mask, bool).reshape(-1)
    weights = np.repeat(keep[pixels, None], 3, axis=1).astype(np.float64)
    held = image.held.reshape(-1, 3)[pixels]
    encode, _, n = flatten(layout.parameters)
    z0 = encode(layout.before)
    dtype = jnp.result_type(float)
    sizes, batches = layout.sizes, []
    for members in ([i for i, k in enumerate(sizes) if k <= SMALL], [i for i, k in enumerate(sizes) if k > SMALL]):
        if members:
            width = max(max(sizes[i] for i in members), 1)
            batches.append(_batch(layout, [layout.groups[i] for i in members], z0, n, width, dtype))
    candidates = Candidates(
        model,
        jnp.asarray(decoded(held, image.encoding), dtype),
        jnp.asarray(pixels, jnp.int32),
        jnp.asarray(weights, dtype),
        tuple(jnp.asarray(layout.before[p.path], dtype) for p in layout.parameters),
        tuple(batches),
    )
    floor = float(np.sum(weights * rounding_variance(held, image.encoding)) / max(np.sum(weights), 1.0))
    steps = QUANTUM * decoded_slope(held, image.encoding) * keep[pixels, None]
    rounding = (held.astype(np.float64).ravel(), steps.ravel()) if image.eight_bit else None
    return candidates, floor, rounding


def _batch(layout: Layout, groups: list[Group], z0: np.ndarray, n: int, width: int, dtype):
    """(z_g, S_g, uses_g) stacked for `groups`, S_g padded with zero columns to `width`."""
    starts = np.tile(z0, (len(groups), 1))
    selections = np.zeros((len(groups), n, width))
    uses = np.zeros((len(groups), len(layout.parameters)), bool)
    for row, g in enumerate(groups):
        column = 0
        for path in g.paths:
            for i in range(layout.parameter(path).transform.size):
                selections[row, layout.offsets[path] + i, column] = 1.0
                column += 1
        frame = {path: value for i in g.frames for path, value in layout.frames[i].items()}
        for path, value in frame.items():
            p = layout.parameter(path)
            starts[row, layout.offsets[path] : layout.offsets[path] + p.transform.size] = p.transform.encode(value)
        uses[row] = [p.path in g.paths or p.path in frame for p in layout.parameters]
    return jnp.asarray(starts, dtype), jnp.asarray(selections, dtype), jnp.asarray(uses)
