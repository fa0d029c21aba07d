"""How well the images determine the fitted values: standard errors, what they cannot tell
apart, and whether the solve converged."""

import dataclasses
import functools
from collections.abc import Callable, Sequence

import equinox as eqx
import numpy as np
import optimistix as optx
from jaxtyping import Float

from .._least_squares import covariance as gauss_newton, sums
from .._params import Parameter, scene_scale
from .._scene import Scene, keys
from .._target import Rounding
from ._problem import Problem, light_unknowns
from ._solvers import STATIONARY, least_decrease


def verdict(outcome, name: str, residual: np.ndarray, jacobian: np.ndarray) -> tuple[bool, str]:
    """Whether the solve converged, and why it stopped, in words.

    A solve that ran to `max_steps` is converged all the same when it is stationary: when a full
    Gauss–Newton step δ = J⁺r, here in float64, would lower the cost by ½‖Jδ‖² ≤ `least_decrease`
    (BFGS has no such test of its own; the Gauss–Newton solvers' is `StopWhenStationary`'s)."""
    said = optx.RESULTS[outcome]  # read on the host: comparing the items runs a JAX program
    if said == optx.RESULTS[optx.RESULTS.successful]:
        return True, name
    if said != optx.RESULTS[optx.RESULTS.nonlinear_max_steps_reached]:
        return False, f"{name} ({said})"
    step = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
    predicted, cost = 0.5 * float(np.sum((jacobian @ step) ** 2)), 0.5 * float(residual @ residual)
    threshold = least_decrease(cost, *jacobian.shape)
    length = np.sqrt(STATIONARY * predicted / threshold) if predicted > 0 else 0.0  # in standard errors
    if predicted <= threshold:
        return True, (
            f"{name} (stopped at max_steps, stationary: a Gauss-Newton step would move the values by "
            f"{length:.2g} standard errors)"
        )
    return False, (
        f"{name} (max_steps reached while the cost still falls: a Gauss-Newton step would move the "
        f"values by {length:.2g} standard errors; raise max_steps)"
    )


def widened(problem: Problem, path: str, interval: tuple[float, float], stderr: dict):
    """A cutoff's interval, found with its spot's axis as fitted, widened on each side by three
    standard errors of the axis's angle when the axis is free too: turning the axis by α moves
    the cone's edge by at most α, and the cutoff that keeps it in place with it. Also the words
    that say so (empty when the axis is held)."""
    light = next(p.slots[0].index for p in problem.parameters if p.path == path)
    axis = light_unknowns(problem).get((light, "spot_direction"))
    if axis is None:
        return interval, ""
    angle = 3 * np.degrees(np.sqrt(np.sum(np.square(stderr[axis[1].path]))))
    return (interval[0] - angle, interval[1] + angle), (
        f" ({interval_text(*interval)} with the axis as fitted, widened by 3 of its standard errors, {angle:.2g}°)"
    )


def interval_text(low: float, high: float) -> str:
    """(low, high] with the fewest significant digits (4 at least) that tell its ends apart."""
    digits = next((d for d in range(4, 10) if f"{low:.{d}g}" != f"{high:.{d}g}"), 10)
    return f"({low:.{digits}g}, {high:.{digits}g}]"


def covariance(
    problem: Problem,
    r: Float[np.ndarray, " M"],
    jacobian: Float[np.ndarray, "M N"],
    rounding: Rounding | None,
    hold: np.ndarray,
    modelled: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """The unknowns' covariance Σ_z; by how much the residuals' correlation widened each unknown's
    standard error over the model's, the residuals' correlation length and the tile size.

    The residuals are noise (or a mismatch) plus, on 8-bit targets, the rounding. The model:
    σ²(JᵀJ)⁻¹ + J⁺CJ⁺ᵀ (`_least_squares.covariance`). On an 8-bit target C is the rounding's
    covariance (`_target.rounding_covariance`: errors that are a function of the true values,
    alike where the values are alike), and σ² the rest of the residuals' variance, σ̂² − mean
    q²/12 (`_target.rounding_errors`), σ̂² = Σr²/(m − n); elsewhere σ² = σ̂² and C = 0. The
    rounding is in the values the files hold (`rounding`; None: the targets are not 8-bit), so
    q is the step 1/255 there, in the compared units: 1/255 for linear targets, 1/255·d(decoded)/
    d(held) for sRGB ones.

    The noise's share σ²(JᵀJ)⁻¹ is widened, unknown by unknown, by `robust_widening`, where the
    residuals are correlated: a target the model did not make (another renderer, a camera)
    leaves residuals that are not noise but correlated over many pixels. The rounding's share is
    modelled, not estimated, and is not widened.

    An exact fit (residual RMS ρ under ROUNDING: a float render of the model itself) has no
    noise to average. Its residuals are the rounding of two float32 evaluations of the model,
    which can round alike at every vertex in just the way a change of a value would (a light's
    direction, rounded the same way everywhere, is a moved light), so no count of pixels averages
    them out: each unknown's standard error is then at least Σᵢ|J⁺ₖᵢ|·ρ, what a rounding of ρ at
    every residual, each of the sign that moves it most, would move it by.

    Where the solver stopped short of the optimum (a tolerance met along a weakly determined
    direction, or float32 rounding in the residuals), the Gauss–Newton step δ = J⁺r that would
    remain is added too, as δδᵀ: a noise-free fit is then not claimed to be exact. A value held
    at a bound (`hold`) has its column in J, its one-sided derivative, and so its error as if
    it were free, for its confidence limit; it takes no step.

    `modelled`: a share of the covariance from an error the noise model knows besides (a JPEG's
    compression, `_compression`), added to the independent-noise model's before the robust
    errors are compared with it: the residuals' correlation widens only what it does not explain.
    """
    owners = [p for p in problem.parameters for _ in range(p.transform.size)]
    J = jacobian * ~np.array([p.stepwise for p in owners])  # stepwise values' errors are their steps
    m, n = J.shape
    variance = float(r @ r) / max(m - n, 1)
    known = np.zeros((n, n)) if modelled is None else modelled
    free = J * (hold == 0)
    step = np.linalg.pinv(free.T @ free, rcond=1e-12, hermitian=True) @ (free.T @ r)
    rms = np.sqrt(np.mean(r * r))
    if rms <= ROUNDING:  # an exact fit: what is left is float32's rounding, not a mismatch
        independent, _, pseudo_inverse = gauss_newton(J, variance)
        floor = np.abs(pseudo_inverse) @ np.full(m, rms)
        return independent + known + np.outer(step, step) + np.diag(floor**2), np.ones(n), 0.0, 0
    noise, rounded = (variance, None) if rounding is None else rounding.model(r, variance)
    model, inverse, _ = gauss_newton(J, noise, rounded)
    model = model + known
    widen, length, tile = robust_widening(problem, r, J, inverse, variance, known)
    cov = model + (noise * inverse + known) * (np.outer(widen, widen) - 1)  # the noise's share widened
    widened = np.sqrt(np.diag(cov) / np.maximum(np.diag(model), 1e-300))
    return cov + np.outer(step, step), widened, length, tile


def robust_widening(
    problem: Problem, r: np.ndarray, J: np.ndarray, inverse: np.ndarray, variance: float, known: np.ndarray
) -> tuple[np.ndarray, float, int]:
    """By how much each unknown's standard error from the residuals r counted as independent
    noise of their `variance` σ̂², σ̂²·A with A = (JᵀJ)⁻¹ (`inverse`), plus the `known` share
    (`covariance`'s `modelled`), is to be widened, at least 1; the residuals' correlation length
    and the tile size.

    Cluster-robust (the sandwich): A·(Σ_b sᵦsᵦᵀ)·A, sᵦ = Jᵦᵀrᵦ over the residuals of each square
    tile b of pixels, tiles four times the residuals' correlation length wide (8 pixels at
    least): residuals correlated over many pixels, which independent noise would count as many
    draws, count as one draw per tile. The widening is the robust error over the independent
    one, where it is larger. (Not where the residuals' RMS is under ROUNDING: float32 renders
    of the model itself leave that much, correlated as the interpolation that made them.)"""
    length = correlation_length(problem, r)
    tile = max(8, int(np.ceil(4 * length)))
    scores = sums(_tiles(problem, tile), J * r[:, None])
    count = len(scores)
    robust = count / max(count - 1, 1) * inverse @ (scores.T @ scores) @ inverse
    scale = np.sqrt(np.maximum(np.diag(robust), 0.0) / np.maximum(variance * np.diag(inverse) + np.diag(known), 1e-300))
    return np.maximum(scale, 1.0), length, tile


class Spread(eqx.Module):
    """The unknowns' covariance at a solution and what it rests on (`covariance`): the factor by
    which the cluster-robust errors widened each unknown's, the residuals' correlation length and
    the tile size; and the unknowns the images do not determine, with the words that say why
    (`identifiability`)."""

    cov: np.ndarray
    widen: np.ndarray
    length: float
    tile: int
    undetermined: np.ndarray
    entangled: list[str]


def spread(
    problem: Problem,
    r: Float[np.ndarray, " M"],
    jacobian: Float[np.ndarray, "M N"],
    rounding: Rounding | None,
    hold: np.ndarray,
    scene: Scene,
    values: dict[str, np.ndarray],
    modelled: np.ndarray | None = None,
) -> Spread:
    """The `Spread` at a solution: r and J there, in float64, the values held (`hold`), the fitted
    `values` (path → value, for the words), and `covariance`'s `modelled` share."""
    cov, widen, length, tile = covariance(problem, r, jacobian, rounding, hold, modelled)
    owners = [p for p in problem.parameters for _ in range(p.transform.size)]
    undetermined, entangled = identifiability(jacobian.T @ jacobian, owners, scene, values)
    return Spread(cov, widen, length, tile, undetermined, entangled)


def standard_errors(
    spread: Spread,
    D: Float[np.ndarray, "K N"],
    values: dict[str, np.ndarray],
    shift: Callable[[], np.ndarray | None] = lambda: None,
):
    """Standard errors from the unknowns' covariance Σ_z (`spread`), mapped to the file's units
    through the reparameterisation's Jacobian D: Σ = D·Σ_z·Dᵀ; what the images do not determine;
    how much the residuals' correlation widened the errors (with its length and tile size); and
    Σ_z. Where that shows a model mismatch, `shift()` is the unknowns' discretisation shift δ
    (see `_finer`), or None: δδᵀ is added to Σ_z."""
    cov, widen, undetermined = spread.cov.copy(), spread.widen, spread.undetermined
    live = np.setdiff1d(np.arange(len(widen)), undetermined)
    most = float(np.max(widen[live])) if len(live) else 1.0
    delta = shift() if most > WIDENED else None
    grown = 1.0
    if delta is not None:
        before = np.diag(cov)[live]
        cov = cov + np.outer(delta, delta)
        grown = float(np.max(np.sqrt(np.diag(cov)[live] / np.maximum(before, 1e-300)))) if len(live) else 1.0
    cov[undetermined, :] = cov[:, undetermined] = 0.0
    variance = np.einsum("ij,jk,ik->i", D, cov, D)
    variance[np.abs(D[:, undetermined]).sum(axis=1) > 0] = np.inf
    stderr, offset = {}, 0
    for path, value in values.items():
        size = int(np.size(value))
        stderr[path] = np.sqrt(np.maximum(variance[offset : offset + size], 0.0)).reshape(np.shape(value))
        offset += size
    return stderr, list(spread.entangled), Mismatch(spread.length, spread.tile, most, grown), cov


def cutoff_estimates(problem: Problem, intervals: dict, values: dict, stderr: dict, limits: dict, lighting):
    """Each searched cutoff's interval (`widened`) as its estimate, in `values`, `stderr` and
    `limits` (changed in place): at GL's bound with its lower limit where the interval reaches
    it (the cone's edge may lie anywhere up to the bound), else its middle ± a uniform error.
    Returns `lighting` with those values, the words that say so, and the intervals."""
    intervals = {path: widened(problem, path, interval, stderr) for path, interval in intervals.items()}
    words = []
    for path, ((low, high), why) in intervals.items():
        p = next(p for p in problem.parameters if p.path == path)
        if high >= p.transform.high:
            values[path], stderr[path] = np.asarray(p.transform.high), np.asarray(np.nan)
            limits[path] = np.asarray(low)
            lighting = p.set(lighting, values[path])
            how = f"reported at GL's bound {p.transform.high:g}, with its lower limit"
        else:
            values[path] = np.asarray((low + high) / 2)
            stderr[path] = np.asarray((high - low) / (2 * np.sqrt(3.0)))
            how = "reported as its middle ± a uniform error"
        words.append(
            f"{path} changes the image only in steps, as the cone passes a vertex: it lies in "
            f"{interval_text(low, high)}{why}, {how}"
        )
    return lighting, words, {path: interval for path, (interval, _) in intervals.items()}


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """How far the residuals are from independent noise: their correlation `length` (pixels at
    which their autocorrelation falls below 1/e), the `tile` the robust errors are clustered in,
    the most any standard error was `widened` over the model's (noise and rounding), and the most
    the model's discretisation then grew one (`finer`; 1 where it was not added)."""

    length: float
    tile: int
    widened: float
    finer: float = 1.0

    def words(self) -> str:
        """The report's line, when the residuals' structure widened the errors (by over WIDENED)."""
        if self.widened <= WIDENED:
            return ""
        return (
            f"model mismatch: residuals correlated over ~{self.length:.2g} pixels, not independent noise; standard "
            f"errors widened up to {self.widened:.3g}x (cluster-robust over {self.tile}x{self.tile}-pixel tiles)"
            + (
                f", then up to {self.finer:.3g}x by the shift the fit would make were the scene drawn finer (lit per "
                "pixel, tessellated finer, 2x2 samples per pixel)"
                if self.finer > 1.0
                else ""
            )
        )


WIDENED = 2.0  # in-model targets widen by at most this (the tests check it): beyond it, a mismatch
ROUNDING = 1e-5  # colour units: 1/400 of an 8-bit step


def _residual_images(problem: Problem, r: np.ndarray) -> list[np.ndarray]:
    """Each view's residuals as an (H, W) image (the channels' mean), NaN at pixels not fitted."""
    images, offset = [], 0
    for model, pixels in zip(problem.models, problem.pixels):
        height, width = model.renderer.shape
        count = len(pixels)
        image = np.full(height * width, np.nan)
        image[np.asarray(pixels)] = r[offset : offset + 3 * count].reshape(count, 3).mean(axis=1)
        images.append(image.reshape(height, width))
        offset += 3 * count
    return images


def correlation_length(problem: Problem, r: np.ndarray) -> float:
    """The lag, in pixels, at which the residual images' autocorrelation (over their fitted
    pixels, along rows and columns, pooled over views) falls below 1/e: under 1 for independent
    noise."""
    images = [i - np.nanmean(i) for i in _residual_images(problem, r)]
    variance = np.nanmean(np.concatenate([i[np.isfinite(i)] for i in images]) ** 2)
    if not variance > 0:
        return 0.0
    before, longest = 1.0, min(min(i.shape) for i in images) // 2
    for lag in range(1, longest + 1):
        products = [a * b for i in images for a, b in ((i[:, :-lag], i[:, lag:]), (i[:-lag], i[lag:]))]
        now = np.nanmean(np.concatenate([p[np.isfinite(p)] for p in products])) / variance
        if now < np.exp(-1):  # interpolated between this lag and the one before
            return float(lag - 1 + (before - np.exp(-1)) / (before - now))
        before = now
    return float(longest)


def _tiles(problem: Problem, size: int) -> np.ndarray:
    """For each residual (view, pixel, channel), the label of its square tile of `size` pixels."""
    labels, first = [], 0
    for model, pixels in zip(problem.models, problem.pixels):
        height, width = model.renderer.shape
        y, x = np.divmod(np.asarray(pixels), width)
        across = -(-width // size)
        tile = (y // size) * across + x // size
        _, tile = np.unique(tile, return_inverse=True)
        labels.append(np.repeat(tile + first, 3))
        first += int(tile.max()) + 1 if len(tile) else 0
    return np.concatenate(labels)


MOVES = 0.05  # an unknown's share of an undetermined combination (unit length) that it moves with


def identifiability(
    JtJ: np.ndarray, owners: Sequence[Parameter], scene: Scene, values: dict | None = None
) -> tuple[np.ndarray, list[str]]:
    """Unknowns the images do not determine, and why in words: a value with no effect on any
    fitted pixel, or a combination of values whose effects cancel (an eigenvector of the
    column-normalised JᵀJ whose eigenvalue is under 1e-6 of the largest); the words give a
    product's value from the fitted `values` (path → value), when given."""
    norms = np.sqrt(np.diag(JtJ))
    dead = (norms <= 1e-12 * max(norms.max(), 1e-300)) & ~np.array([p.stepwise for p in owners])
    messages = [
        f"{path} does not change any fitted pixel (hidden, outside a spot, saturated, or multiplied by zero)"
        for path in dict.fromkeys(owners[i].path for i in np.flatnonzero(dead))
    ]
    live = np.flatnonzero(norms > 1e-12 * max(norms.max(), 1e-300))
    undetermined = set(np.flatnonzero(dead))
    if len(live) > 1:
        normalised = JtJ[np.ix_(live, live)] / np.outer(norms[live], norms[live])
        eigenvalues, vectors = np.linalg.eigh(normalised)
        for value, vector in zip(eigenvalues, vectors.T):
            if value > 1e-6 * eigenvalues[-1]:
                break
            involved = live[np.abs(vector) > 0.2]
            # every unknown that moves along the combination is undetermined, though the words name
            # the main ones: a green and blue light colour on a red object move little with it
            undetermined |= set(live[np.abs(vector) > MOVES])
            paths = list(dict.fromkeys(owners[i].path for i in involved))
            messages.append(_entangled_words(paths, [owners[i] for i in involved], scene, values))
    return np.array(sorted(undetermined), dtype=int), list(dict.fromkeys(messages))


def _entangled_words(paths: list[str], owners: list[Parameter], scene: Scene, values: dict | None) -> str:
    targets = [p.target for p in owners]
    if all(t.kind == "light" and t.key in keys.ATTENUATIONS for t in targets):
        light = scene.light(targets[0].index)
        centre, radius = scene_scale(scene)
        distance = np.linalg.norm(light.position / light.w - centre) if not light.directional else np.inf
        return (
            f"{' and '.join(paths)} cannot be separated: the light is {distance:.3g} units from objects "
            f"{2 * radius:.3g} across, so 1/(k0 + k1·d + k2·d²) barely changes over them and only its value "
            "there is determined; fix all but one, or move the light closer"
        )
    colours = (*keys.MATERIAL_COLOURS, "ambient_and_diffuse")
    if any(t.kind == "camera" for t in targets) and all(t.key in colours for t in targets if t.kind != "camera"):
        product = ""
        if values is not None:
            value = functools.reduce(np.multiply, (np.asarray(values[p]) for p in paths))
            product = f" = {np.array2string(value, precision=4, separator=', ')}"
        return (
            f"{' and '.join(paths)} appear only as a product (the camera's exposure multiplies every colour GL "
            f"makes): their product{product} is determined, not each alone; fix one of them"
        )
    if (
        all(t.key in colours for t in targets)
        and len({p.group for p in owners}) > 1
        and len({t.key for t in targets}) <= 2
    ):
        return (
            f"{' and '.join(paths)} appear only as a product (GL multiplies light and material colours "
            "channel by channel); fix one of them"
        )
    return (
        f"{' and '.join(paths)} change the image in the same way, so the images do not tell them apart; "
        "fix all but one, or add a view or a light that separates them"
    )
