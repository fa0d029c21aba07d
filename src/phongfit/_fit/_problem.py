"""A fit's residuals as a function of the solver's unknowns: the targets, the robust losses and
the problem the solvers see."""

import dataclasses
import pathlib
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._lossy import Compression, compression_of, estimated_compression
from .._params import ImageModel, Parameter, flatten, parametrize, scene_scale
from .._scene import Scene
from .._target import QUANTUM, Rounding, decoded, decoded_slope, load_mask, read_target
from ._options import FitOptions


def _robust(loss: str, scale: float):
    """r ↦ r̃ with Σr̃² = Σ c²·ρ((r/c)²): Huber's ρ(s) = s (s ≤ 1), 2√s − 1; Cauchy's log(1 + s)."""
    if loss == "linear":
        return lambda r: r

    def rho(s):
        if loss == "huber":
            return jnp.where(s <= 1, s, 2 * jnp.sqrt(jnp.where(s <= 1, 1.0, s)) - 1)
        return jnp.log1p(s)

    def transform(r):
        s = (r / scale) ** 2
        positive = s > 0
        factor = jnp.where(positive, jnp.sqrt(rho(jnp.where(positive, s, 1.0)) / jnp.where(positive, s, 1.0)), 1.0)
        return r * factor

    return transform


class Problem(eqx.Module):
    """Residuals of all views as a function of the flat unknowns z: at each view's fitted
    `pixels` (flat indices into the image), whose colours are row `sources` of its covered
    pixels' colours, or the clear colour (the row past them) for background pixels. A solver
    moves only the unknowns where `moving` is 1: it sees no derivative for the others."""

    models: tuple[ImageModel, ...]
    targets: tuple[Float[Array, "P 3"], ...]
    pixels: tuple[Array, ...]
    sources: tuple[Int[Array, " P"], ...]
    weights: tuple[Float[Array, " P"], ...]
    moving: Float[Array, " N"]
    hold: Float[Array, " N"]
    parameters: tuple[Parameter, ...] = eqx.field(static=True)
    loss: str = eqx.field(static=True)
    loss_scale: float = eqx.field(static=True)

    def decode(self, z):
        return flatten(self.parameters)[1](z, self.hold)

    def renders(self, z):
        return _renders(self, z)

    def residuals(self, z):
        robust = _robust(self.loss, self.loss_scale)
        return jnp.concatenate(
            [(robust(r - t) * w[:, None]).ravel() for r, t, w in zip(self.renders(z), self.targets, self.weights)]
        )

    def __call__(self, z, args=None):
        return _through_jacobian(self.residuals, self.moving)(z)

    def padded(self, sizes: Sequence[int]) -> "Problem":
        """The same residuals with view v's pixels padded to `sizes[v]` by weight-0 copies of its
        first pixel: equal shapes for a batch of fits, or pixels divisible among devices."""
        pad = [s - len(p) for s, p in zip(sizes, self.pixels)]
        grow = lambda x, k, fill: np.concatenate([x, np.broadcast_to(fill, (k, *np.shape(x)[1:]))])
        return dataclasses.replace(
            self,
            targets=tuple(grow(t, k, t[0]) for t, k in zip(self.targets, pad)),
            pixels=tuple(grow(p, k, p[0]) for p, k in zip(self.pixels, pad)),
            sources=tuple(grow(s, k, s[0]) for s, k in zip(self.sources, pad)),
            weights=tuple(grow(w, k, 0.0) for w, k in zip(self.weights, pad)),
        )


@eqx.filter_jit
def _renders(problem: Problem, z) -> list[Float[Array, "P 3"]]:
    """Each view's colours at its fitted pixels, jitted on its own: a solve calls the residuals
    and their derivatives many times while it is traced, and this traces the render once."""
    params = problem.decode(z)
    renders = []
    for model, source in zip(problem.models, problem.sources):
        r = model.renderer
        lighting = model.with_params(params)
        colours = jnp.concatenate([r.colours(lighting), r.clear(lighting)[None]])
        renders.append(colours[source, :3])
    return renders


def _through_jacobian(f, moving):
    """`f` with its JVP taken through its Jacobian J = ∂f/∂z, materialised by one `jacfwd`:
    ṙ = J·(m ⊙ ż), m the 0/1 mask of the unknowns a solver may move. Where m is 1 the
    derivatives are the same; what a solver linearises, transposes (for Jᵀr) and materialises
    is then a matrix rather than the render's own linearisation and reverse mode, so the
    compiled solve is a third of the size and compiles about three times faster."""

    @jax.custom_jvp
    def through(z):
        return f(z)

    @through.defjvp
    def jvp(primals, tangents):
        (z,), (dz,) = primals, tangents
        return f(z), jax.jacfwd(f)(z) @ (moving * dz)

    return through


def holding(problem: Problem, hold: np.ndarray) -> Problem:
    """`problem` (or its arrays, or a batch of problems with `hold` one row per fit) with the
    unknowns `hold` marks held at their bounds (−1 low, +1 high), and not moving."""
    put = lambda x, like: jax.device_put(np.asarray(x, like.dtype), like.sharding)
    return dataclasses.replace(problem, hold=put(hold, problem.hold), moving=put(hold == 0, problem.moving))


def light_unknowns(problem: Problem) -> dict[tuple[int, str], tuple[int, Parameter]]:
    """(light index, key) → where the free light value's unknowns start in z, and its parameter."""
    offsets = np.cumsum([0] + [p.transform.size for p in problem.parameters])
    return {
        (p.slots[0].index, p.target.key): (int(o), p)
        for p, o in zip(problem.parameters, offsets)
        if p.target.kind == "light"
    }


@dataclasses.dataclass(frozen=True)
class Setup:
    """One fit's problem before solving: the residuals, the views they come from, the start, and
    the targets' rounding (modelled as 8-bit where `eight_bit`), how each view's target was
    compressed (`compressions`: JPEG's settings, None for a target that was not), and the first
    view's whole target, decoded, for the result's figure."""

    problem: Problem
    scenes: list[Scene]
    start_values: dict[str, np.ndarray]
    z_starts: np.ndarray
    eight_bit: bool
    rounding: Rounding
    encoding: str
    shown: np.ndarray
    compressions: tuple[Compression | None, ...] = ()

    @property
    def lossy(self) -> bool:
        return any(c is not None for c in self.compressions)


def make_setup(scenes: Sequence[Scene], targets, masks, free: Sequence[str], options: FitOptions, models=None) -> Setup:
    """The residuals of `targets` against the renders of `scenes` (their `models`, when the
    visibility has been traced already), and the starting points."""
    views, images, held, pixels, sources, compressions, eight_bit = [], [], [], [], [], [], True
    for k, (s, t, m) in enumerate(zip(scenes, targets, masks)):
        model = models[k] if models is not None else parametrize(s, free)[1].model
        image, is_8bit = read_target(t, s, options.encoding, options.lossy)
        if k == 0:
            shown = decoded(image[..., :3], options.encoding)
        compressions.append(_compression(t, image, is_8bit) if options.lossy else None)
        eight_bit &= is_8bit and compressions[-1] is None
        covered = np.asarray(model.renderer.pixel)
        row = np.full(s.camera.height * s.camera.width, len(covered))  # the clear colour's row
        row[covered] = np.arange(len(covered))
        keep = np.ones(row.size, bool) if options.include_background else row < len(covered)
        if m is not None:
            keep &= load_mask(m, t, image)
        views.append(model)
        pixels.append(np.flatnonzero(keep))
        sources.append(row[keep])
        held.append(image[..., :3].reshape(-1, 3)[keep])
        images.append(decoded(held[-1], options.encoding))
    parameters = views[0].parameters
    encode = flatten(parameters)[0]
    start_values = {p.path: np.asarray(p.get(views[0].lighting)) for p in parameters}
    problem = Problem(
        tuple(views),
        tuple(map(jax.device_put, images)),
        tuple(map(jax.device_put, pixels)),
        tuple(jax.device_put(s.astype(np.int32)) for s in sources),
        tuple(jax.device_put(np.ones(len(p))) for p in pixels),
        jax.device_put(np.ones(len(encode(start_values)))),
        jax.device_put(np.zeros(len(encode(start_values)))),
        parameters,
        options.loss,
        options.loss_scale,
    )
    starts = options.starts
    if starts is None:
        starts = 8 if any(p.is_light_position for p in parameters) else 1
    z_starts = spread_starts(parameters, scenes, encode(start_values), starts, options.seed)
    step = [QUANTUM * decoded_slope(h, options.encoding).ravel() for h in held]
    return Setup(
        problem,
        list(scenes),
        start_values,
        z_starts,
        eight_bit,
        Rounding(tuple(held), np.concatenate(step)),
        options.encoding,
        shown,
        tuple(compressions),
    )


def _compression(target, image: np.ndarray, eight_bit: bool) -> Compression | None:
    """How a target fitted by the lossy route was compressed: as its JPEG file says, else estimated
    from its pixels where they are 8-bit (an array or PNG decoded from a JPEG); None for a float
    target, which no JPEG made."""
    read = compression_of(target) if isinstance(target, (str, pathlib.Path)) else None
    return read or (estimated_compression(image) if eight_bit else None)


def spread_starts(
    parameters: Sequence[Parameter], scenes: Sequence[Scene], z0: np.ndarray, count: int, seed: int
) -> np.ndarray:
    """`count` starting points: the scene's own first, then light positions spread over a box
    around the scene (half-width: the start's distance from the scene's centre), other values
    as given (a spot cutoff's, which a search places, among them)."""
    rng = np.random.default_rng(seed)
    starts = np.tile(z0, (count, 1))
    offset = 0
    centre, radius = scene_scale(scenes[0])
    for p in parameters:
        size = p.transform.size
        if p.is_light_position:
            start = np.asarray(p.transform.decode(z0[offset : offset + 3]))
            half = max(float(np.linalg.norm(start - centre)), 2 * radius)
            for k in range(1, count):
                starts[k, offset : offset + 3] = p.transform.encode(centre + rng.uniform(-half, half, 3))
        offset += size
    return starts
