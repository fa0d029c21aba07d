"""The model at a solve's solution: what a fit's result is made from, and the fitted render's quality."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._compile import cached
from .._lighting import shade_objects
from .._state import Lighting
from ._problem import Problem, Setup


class Evaluation(eqx.Module):
    """What a result needs of the model at the solution z: the residuals there and at the start,
    each view's fitted pixels, the Jacobian, the Jacobian D of the values in the file's units
    with respect to z, how many lit colour channels clamp at 1, and the fitted values and
    lighting (view 0's)."""

    residual: Float[Array, " M"]
    start_residual: Float[Array, " M"]
    renders: tuple[Float[Array, "P 3"], ...]
    jacobian: Float[Array, "M N"]
    units: Float[Array, "K N"]
    clamped: Array
    values: dict[str, Array]
    lighting: Lighting


def evaluation_at(problem: Problem, z, z0, at_z=None) -> Evaluation:
    """The `Evaluation` at z; `at_z`: the residuals and Jacobian there, when already known."""
    residual, jacobian = at_z if at_z is not None else (problem.residuals(z), jax.jacfwd(problem.residuals)(z))
    clamped = 0
    for model in problem.models:
        r = model.renderer
        for front, back in shade_objects(model.with_params(problem.decode(z)), r.view, r.light_slots, r.points):
            clamped += jnp.sum(front[:, :3] >= 1.0) + jnp.sum(back[:, :3] >= 1.0)
    in_units = lambda z: jnp.concatenate([jnp.ravel(v) for v in problem.decode(z).values()])
    values = problem.decode(z)
    return Evaluation(
        residual,
        problem.residuals(z0),
        tuple(problem.renders(z)),
        jacobian,
        jax.jacfwd(in_units)(z),
        clamped,
        values,
        problem.models[0].with_params(values),
    )


# Programs that run once per fit: XLA's backend optimisations (LLVM -O3) would cost them more
# compile time than they save in their one run.
RUN_ONCE = {"xla_backend_optimization_level": 0}


def evaluate(problem: Problem, z, z0, at_z=None) -> Evaluation:
    """`evaluation_at`, compiled once per problem structure."""
    return cached("evaluation", evaluation_at, (problem, z, z0, at_z), RUN_ONCE)


def evaluate_batch(problems: Problem, zs, z0s, at_zs) -> Evaluation:
    """`evaluation_at` of each of a batch of problems (a leading axis on their arrays)."""
    return cached("evaluations", _evaluations, (problems, zs, z0s, at_zs), RUN_ONCE)


def _evaluations(problems: Problem, zs, z0s, at_zs) -> Evaluation:
    dynamic, static = eqx.partition(problems, eqx.is_array)
    return jax.vmap(lambda d, z, z0, at_z: evaluation_at(eqx.combine(d, static), z, z0, at_z))(dynamic, zs, z0s, at_zs)


def own_rows(problem: Problem, padded: Problem) -> np.ndarray:
    """Which residuals of `padded` (`problem.padded(...)`, or one fit of a batch of them) are
    `problem`'s own, in order."""
    rows, offset = [], 0
    for own, pad in zip(problem.pixels, padded.pixels):
        rows.append(np.arange(offset, offset + 3 * len(own)))
        offset += 3 * pad.shape[-1]
    return np.concatenate(rows)


def unpadded(evaluation: Evaluation, k: int, problem: Problem, padded: Problem) -> Evaluation:
    """Fit k's evaluation in a batch of padded problems, cut to `problem`'s own residuals."""
    rows = own_rows(problem, padded)
    pick = lambda tree: jax.tree_util.tree_map(lambda x: x[k], tree)
    return Evaluation(
        evaluation.residual[k, rows],
        evaluation.start_residual[k, rows],
        tuple(r[k, : len(own)] for r, own in zip(evaluation.renders, problem.pixels)),
        evaluation.jacobian[k, rows],
        evaluation.units[k],
        evaluation.clamped[k],
        pick(evaluation.values),
        pick(evaluation.lighting),
    )


def quality(setup: Setup, evaluation: Evaluation, residual: np.ndarray, jacobian: np.ndarray):
    """PSNR (10·log10(1/MSE), colours in [0, 1]) and SSIM (scikit-image) of view 0's fitted
    pixels, and saturation: lit colour channels clamped at 1 (no gradient reaches them), and
    residuals off by over half an 8-bit step whose Jacobian row is zero (nothing the fit may
    change can move them). (scikit-image's PSNR module imports scipy.stats, a quarter of a
    second of every cold fit.)"""
    from skimage.metrics import structural_similarity

    target, pixels = np.asarray(setup.problem.targets[0]), np.asarray(setup.problem.pixels[0])
    fitted = np.asarray(evaluation.renders[0])
    camera = setup.scenes[0].camera
    full_target = np.zeros((camera.height * camera.width, 3), np.float32)
    full_fit = full_target.copy()
    full_target[pixels] = target
    full_fit[pixels] = fitted
    shape = (camera.height, camera.width, 3)
    exact = np.array_equal(target, fitted)
    psnr = np.inf if exact else float(-10 * np.log10(np.mean((target - fitted) ** 2, dtype=np.float64)))
    ssim = float(
        structural_similarity(full_target.reshape(shape), full_fit.reshape(shape), data_range=1.0, channel_axis=-1)
    )
    stuck = int(np.sum((np.abs(residual) > setup.rounding.step / 2) & ~np.any(jacobian != 0, axis=1)))
    return psnr, ssim, {"clamped": int(evaluation.clamped), "stuck": stuck}
