"""Fitting: free lighting values recovered from target images by second-order least squares
(optimistix), with multi-start over light positions, standard errors from the Gauss–Newton
covariance and a plain-words account of what the images cannot determine."""

import dataclasses
import functools
import pathlib
import time
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, Int

from . import _safe
from ._errors import SceneError
from ._io import read_image
from ._lighting import Lighting, shade_objects
from ._params import ImageModel, Parameter, flatten, parametrize, scene_scale
from ._scene import Scene, load_scene
from ._solvers import SOLVERS, STATIONARY, last_accepted, least_decrease, solver_name
from ._transforms import Interval

LOSSES = ("linear", "huber", "cauchy")
QUANTUM = 1.0 / 255.0


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What a fit found, and how well the images determine it.

    `values` and `stderr` map each free path to its fitted value and standard error in the scene
    file's units; `cost` is ½Σr² over the fitted pixels (RGB, [0, 1] units); `entangled` lists,
    in words, what the images could not separate.
    """

    scene: Scene
    values: dict[str, np.ndarray]
    stderr: dict[str, np.ndarray]
    start: dict[str, np.ndarray]
    converged: bool
    message: str
    num_steps: int
    cost: float
    start_cost: float
    residuals: int
    starts: int
    compile_time: float
    run_time: float
    psnr: float
    ssim: float
    saturated: dict[str, int]
    entangled: list[str]
    eight_bit: bool
    history: list[float] = dataclasses.field(default_factory=list)
    hypotheses: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    intervals: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)

    def report(self) -> str:
        """A Ceres-style summary: parameters, then the solve, then what to watch."""
        lines = [f"{'parameter':<44} {'start':>24} {'fitted':>24} {'± stderr':>22}"]
        for path, value in self.values.items():
            lines.append(f"{path:<44} {_fmt(self.start[path]):>24} {_fmt(value):>24} {_fmt(self.stderr[path]):>22}")
        lines += [
            "",
            (f"solver: {self.message}; {'converged' if self.converged else 'NOT converged'} in {self.num_steps} steps "
             f"(best of {self.starts} start{'s' if self.starts > 1 else ''})"),
            f"evaluations: {self.num_steps + 1} residual vectors and "
            + ("gradients (reverse mode)" if self.message.startswith("BFGS")
               else "Jacobians (each one linearisation, one JVP per unknown)"),
            f"cost ½Σr²: {self.start_cost:.6g} -> {self.cost:.6g} over {self.residuals} residuals"
            + (" (8-bit target: errors include the quantisation floor)" if self.eight_bit else ""),
            f"time: compile {self.compile_time:.2f} s, solve {self.run_time:.3f} s",
            f"fitted render vs target: PSNR {self.psnr:.2f} dB, SSIM {self.ssim:.4f}",
        ]
        if self.saturated["clamped"] or self.saturated["stuck"]:
            lines.append(
                f"saturated: {self.saturated['clamped']} lit colour channels clamped at 1 in the fit carry no gradient; "
                f"{self.saturated['stuck']} residuals still off by over half an 8-bit step have no gradient to move them"
            )
        lines += [f"not determined: {e}" for e in self.entangled]
        for path, costs in self.hypotheses.items():
            best, *others = sorted(costs, key=costs.get)
            lines.append(f"{path}: {best!r} explains the images (cost {costs[best]:.4g}); "
                         + "; ".join(f"{o!r} leaves {costs[o]:.4g} ({costs[o] / max(costs[best], 1e-300):.3g}x)" for o in others))
        return "\n".join(lines)


def _fmt(value) -> str:
    if isinstance(value, str):
        return repr(value)
    value = np.asarray(value)
    if value.ndim == 0:
        return f"{float(value):.6g}"
    return "[" + ", ".join(f"{x:.4g}" for x in value) + "]"


def _load_target(target, scene: Scene) -> tuple[np.ndarray, bool]:
    """(H, W, 3) float target and whether it is 8-bit."""
    is_file = isinstance(target, (str, pathlib.Path))
    name = str(target) if is_file else "target array"
    if is_file:
        image = read_image(target)
    else:
        try:
            image = np.asarray(target)
            if image.dtype in (np.uint8, np.uint16):  # k/255 or k/65535, as an image file's are read
                image = image / np.float32(np.iinfo(image.dtype).max)
            elif not np.issubdtype(image.dtype, np.floating):
                raise TypeError
            image = image.astype(np.float32)
        except (TypeError, ValueError):
            got = type(target).__name__ + (f" of {target.dtype}" if hasattr(target, "dtype") else "")
            raise SceneError(name, "", f"must be an image file or an (H, W, 3|4) array of floats, uint8 or uint16; got {got}") from None
    # 8-bit: every value k/255 (a 16-bit PNG's are not); of files, only PNGs are taken as 8-bit
    on_grid = bool(np.all(np.abs(image * 255 - np.round(image * 255)) < 1e-4))
    eight_bit = on_grid and (not is_file or pathlib.Path(target).suffix.lower() == ".png")
    shape = (scene.camera.height, scene.camera.width)
    if image.ndim != 3 or image.shape[:2] != shape or image.shape[2] not in (3, 4):
        raise SceneError(name, "", f"is {image.shape}; the scene renders ({shape[0]}, {shape[1]}, 3 or 4)")
    if not np.all(np.isfinite(image)):
        raise SceneError(name, "", "has NaN or infinite pixels")
    return image[..., :3], eight_bit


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


class _Problem(eqx.Module):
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
    parameters: tuple[Parameter, ...] = eqx.field(static=True)
    loss: str = eqx.field(static=True)
    loss_scale: float = eqx.field(static=True)

    def decode(self, z):
        return flatten(self.parameters)[1](z)

    def renders(self, z):
        return _renders(self, z)

    def residuals(self, z):
        robust = _robust(self.loss, self.loss_scale)
        return jnp.concatenate([(robust(r - t) * w[:, None]).ravel()
                                for r, t, w in zip(self.renders(z), self.targets, self.weights)])

    def __call__(self, z, args=None):
        return _through_jacobian(self.residuals, self.moving)(z)

    def padded(self, sizes: Sequence[int]) -> "_Problem":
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
def _renders(problem: _Problem, z) -> list[Float[Array, "P 3"]]:
    """Each view's colours at its fitted pixels, jitted on its own: a solve calls the residuals
    and their derivatives many times while it is traced, and this traces the render once."""
    params = problem.decode(z)
    renders = []
    for model, source in zip(problem.models, problem.sources):
        r = model.renderer
        colours = jnp.concatenate([r.colours(model.with_params(params)), r.clear_color[None]])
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


STEP_ROUNDS, STEP_KEPT = 4, 4  # rounds, and the starts searched after the first (the best)


def _stepwise(p: Parameter) -> bool:
    return getattr(p.transform, "stepwise", False)


def _cone_angles(problem: _Problem, z, parameter: Parameter) -> np.ndarray:
    """The angles (degrees) between a spot's axis and the direction from the light to each point
    it lights, at the values z: the cutoffs at which the image changes."""
    k = parameter.slots[0].index
    angles = []
    for model in problem.models:
        lighting = model.with_params(problem.decode(z))
        light = lighting.lights[k].in_eye_space(model.renderer.view)
        axis = np.asarray(light.spot_direction) / np.linalg.norm(np.asarray(light.spot_direction))
        for slots, points in zip(model.renderer.light_slots, model.renderer.points):
            if k in slots:
                direction = np.stack(light.direction(_safe.components(points.position)), axis=-1)
                angles.append(np.degrees(np.arccos(np.clip(-direction @ axis, -1.0, 1.0))))
    return np.concatenate(angles) if angles else np.zeros(0)


def _refine_steps(problem: _Problem, z):
    """Each stepwise value moved to the middle of the interval, between two consecutive cone
    angles, where the cost is least, and that interval. The search is coarse to fine: the
    intervals' middles at 64 quantiles of the bracket (at first, all the cone angles), then the
    bracket narrowed to the best one's neighbours, until every interval in it is priced; each
    level is one vmapped batch of renders."""
    intervals, offset = {}, 0
    z = np.asarray(z, dtype=np.float64)
    for p in problem.parameters:
        if _stepwise(p):
            t = p.transform
            events = np.unique(np.clip(_cone_angles(problem, jnp.asarray(z, jnp.result_type(float)), p), t.low, t.high))
            edges = np.unique(np.concatenate([[t.low], events, [t.high]]))
            price = functools.partial(_interval_costs, problem, z, offset, t, edges)
            lo, hi = 0, len(edges) - 2
            while True:
                which = np.unique(np.linspace(lo, hi, min(COARSE, hi - lo + 1)).round().astype(int))
                costs = price(which)
                k = int(np.argmin(costs))
                if len(which) == hi - lo + 1:
                    break
                lo, hi = which[max(k - 1, 0)], which[min(k + 1, len(which) - 1)]
            low, high = _same_cost_run(price, which, costs, k, len(edges) - 1)
            intervals[p.path] = (float(edges[low]), float(edges[high + 1]))
            z[offset] = t.encode(sum(intervals[p.path]) / 2)[0]
        offset += p.transform.size
    return z, intervals


def _same_cost_run(price, which, costs, k: int, count: int) -> tuple[int, int]:
    """The first and last of the consecutive intervals around interval which[k] that cost the
    same as it, pricing more beyond `which` (of `count` in all) while the run reaches its ends.
    Neighbours with the same cost differ only in points no fitted pixel shows (the far side of
    an object inside the cone): the value is determined only to their union."""
    low = high = k
    while True:
        same = np.isclose(costs, costs[k], rtol=1e-6, atol=0.0)
        while low > 0 and same[low - 1]:
            low -= 1
        while high < len(costs) - 1 and same[high + 1]:
            high += 1
        if low == 0 and which[0] > 0:
            more = np.arange(max(which[0] - COARSE, 0), which[0])
        elif high == len(costs) - 1 and which[-1] < count - 1:
            more = np.arange(which[-1] + 1, min(which[-1] + 1 + COARSE, count))
        else:
            return int(which[low]), int(which[high])
        extra = price(more)
        left = more[0] < which[0]
        which, costs = (np.concatenate([more, which]), np.concatenate([extra, costs])) if left else (
            np.concatenate([which, more]), np.concatenate([costs, extra]))
        k, low, high = (k + len(more), low + len(more), high + len(more)) if left else (k, low, high)


COARSE = 64


def _interval_costs(problem: _Problem, z, offset: int, t, edges, which) -> np.ndarray:
    """The cost with the stepwise unknown at `offset` in the middle of each interval `which`."""
    candidates = np.tile(z, (len(which), 1))
    candidates[:, offset] = t.encode((edges[which] + edges[which + 1]) / 2)
    return _batched(_costs, problem, candidates)


def _batched(function, problem: _Problem, candidates: np.ndarray):
    """`function(problem, rows)` at the rows of `candidates`, as one batch padded to a power of
    two rows (few shapes, few compilations)."""
    padded = int(2 ** np.ceil(np.log2(len(candidates))))
    _LOG["trials"] += len(candidates)
    rows = np.concatenate([candidates, np.repeat(candidates[-1:], padded - len(candidates), axis=0)])
    out = function(problem, jnp.asarray(rows, dtype=jnp.result_type(float)))
    return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=np.float64)[:len(candidates)], out)


@eqx.filter_jit
def _costs(problem: _Problem, zs):
    return jax.vmap(lambda z: 0.5 * jnp.sum(problem(z) ** 2))(zs)


@eqx.filter_jit
def _profiled_costs(problem: _Problem, zs):
    """At each z, the Gauss–Newton step of the unknowns `problem.moving` marks, δ = −J⁺r (the
    held unknowns' columns of J zeroed), and the cost the linearised model predicts after it,
    ½‖r + Jδ‖²: the cost at the held values with the rest fitted again (variable projection)."""

    def profiled(z):
        r = problem.residuals(z)
        J = jax.jacfwd(problem.residuals)(z) * problem.moving
        step = -jnp.linalg.lstsq(J, r)[0]
        return 0.5 * jnp.sum((r + J @ step) ** 2), z + step

    return jax.vmap(profiled)(zs)


CONE_ROUNDS, CONE_GAIN = 8, 1e-4  # at most, and the least relative fall in the cost a round must give to go on
CONE_TURNS = 2  # stencils turned at random tried at each step size before it is halved
CONE_STEPS = (0.02, 0.5, 1e-5)  # first direction step (tangent units ≈ radians), first cutoff step (degrees), last direction step


def _light_unknowns(problem: _Problem) -> dict[tuple[int, str], tuple[int, Parameter]]:
    """(light index, key) → where the free light value's unknowns start in z, and its parameter."""
    offsets = np.cumsum([0] + [p.transform.size for p in problem.parameters])
    return {(p.slots[0].index, p.slots[0].attr): (int(o), p) for p, o in zip(problem.parameters, offsets)
            if p.slots[0].field == "lights"}


def _cones(problem: _Problem) -> list[tuple[int, int | None, Interval | None]]:
    """For each light whose spot direction is free: where its two unknowns start in z, and where
    its cutoff's does with the cutoff's transform (None, None when the cutoff is held)."""
    unknowns = _light_unknowns(problem)
    cones = []
    for (light, key), (offset, _) in unknowns.items():
        if key == "spot_direction":
            cutoff, p = unknowns.get((light, "spot_cutoff"), (None, None))
            cones.append((offset, cutoff, p and p.transform))
    return cones


def _rotation(rng, dims: int) -> np.ndarray:
    """A random rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(dims, dims)))
    return q * np.sign(np.diag(r))


def _search_cone(problem: _Problem, z, direction: int, cutoff: int | None, t: Interval | None) -> np.ndarray:
    """A compass search over a spot's axis (its two tangent coordinates) and cutoff together, on
    the exact cost with the unknowns `problem.moving` marks fitted again at each point
    (`_profiled_costs`): the 2k + 1 points z and z ± h·Reᵢ (R a random rotation) as one batch,
    moving to the best while it beats the centre, else turning R again, and halving h after
    CONE_TURNS turns in a row that found nothing better.

    Moving the axis moves the cone's edge across vertices, which changes the image in steps the
    gradient does not see (a vertex is in the cone or not), and the cutoff must move with it to
    keep the other side of the edge in place; so the two are searched jointly, not followed.
    The cells in which no vertex changes sides are thin slivers in these three coordinates:
    turning the stencil lets the search enter them along any direction."""
    z = np.asarray(z, dtype=np.float64)
    dims = 2 + (cutoff is not None)
    stencil = np.concatenate([np.zeros((1, dims)), np.eye(dims), -np.eye(dims)])
    centre = 0
    h = np.array([CONE_STEPS[0]] * 2 + [CONE_STEPS[1]] * (dims - 2))
    rng, misses = np.random.default_rng(0), 0
    while h[0] >= CONE_STEPS[2]:
        moves = stencil @ _rotation(rng, dims) * h
        candidates = np.tile(z, (len(stencil), 1))
        candidates[:, direction:direction + 2] += moves[:, :2]
        if t is not None:
            value = float(t.decode(jnp.asarray(z[cutoff:cutoff + 1])))
            candidates[:, cutoff] = t.encode(value + moves[:, 2])
        costs, stepped = _batched(_profiled_costs, problem, candidates)
        best = int(np.argmin(costs))
        if costs[best] < costs[centre]:
            z, misses = stepped[best], 0
        else:
            misses += 1
            if misses == CONE_TURNS:
                h, misses = h / 2, 0
    return z


def _starts(parameters: Sequence[Parameter], scenes: Sequence[Scene], z0: np.ndarray, count: int, seed: int) -> np.ndarray:
    """`count` starting points: the scene's own first, then light positions spread over a box
    around the scene (half-width: the start's distance from the scene's centre), other values
    as given."""
    rng = np.random.default_rng(seed)
    starts = np.tile(z0, (count, 1))
    offset = 0
    centre, radius = scene_scale(scenes[0])
    for p in parameters:
        size = p.transform.size
        if _stepwise(p):  # an even grid over the open interval
            t = p.transform
            for k in range(1, count):
                starts[k, offset] = t.encode(t.low + (t.high - t.low) * (k - 0.5) / (count - 1))[0]
        elif p.path.endswith(".position") and size == 3:
            start = np.asarray(p.transform.decode(jnp.asarray(z0[offset:offset + 3])))
            half = max(float(np.linalg.norm(start - centre)), 2 * radius)
            for k in range(1, count):
                starts[k, offset:offset + 3] = p.transform.encode(centre + rng.uniform(-half, half, 3))
        offset += size
    return starts


_COMPILED: dict = {}
_LOG: dict = {"costs": [], "print": False, "trials": 0}  # trials: the points the searches of `_search_steps` price


def _log_step(**info) -> None:
    """optimistix's per-step `verbose` hook: sends the step's cost to the host (a round trip per
    step, so only when a progress line or a cost history is asked for)."""
    cost = info.get("loss_last_accepted_step", info.get("loss", (None, None)))[1]
    if cost is not None:
        jax.debug.callback(_on_step, info["num_steps"][1], cost)


def _on_step(step, cost) -> None:
    if np.max(np.asarray(step)) == 0:  # no accepted step yet: its cost is a placeholder
        return
    best = float(np.min(np.asarray(cost)))
    _LOG["costs"].append(best)
    if _LOG["print"]:
        print(f"  step {int(np.max(np.asarray(step))):4d}  cost {best:.6g}", flush=True)


def _compiled_solver(problem: _Problem, z_starts, optimiser, config: tuple, max_steps: int, batched: bool = False):
    """The whole multi-start solve as one compiled XLA program, compiled once per structure
    (parameters, scene layout, shapes, shardings, and the solver `config` the optimiser was made
    from): a new target or start re-uses it. It returns every start's solution, cost, outcome and
    steps, and the residuals and Jacobian at the best start's solution (`_at_solution`).
    `batched`: `problem` and `z_starts` carry a leading axis of independent fits, all solved in
    the one program."""
    dynamic, static = eqx.partition((problem, z_starts), eqx.is_array)
    leaves = jax.tree_util.tree_leaves(dynamic)
    layout = tuple((x.shape, x.dtype, getattr(x, "sharding", None)) for x in leaves)
    key = (static, jax.tree_util.tree_structure(dynamic), layout, config, max_steps, batched)
    if key not in _COMPILED:

        def solve(problem, z):
            solution = optx.least_squares(problem, optimiser, z, max_steps=max_steps, throw=False)
            r, jacobian = _at_solution(problem, solution)
            return (solution.value, 0.5 * jnp.sum(r * r), solution.result, solution.stats["num_steps"]), (r, jacobian)

        def solve_starts(dynamic):
            problem, z_starts = eqx.combine(dynamic, static)
            if len(z_starts) == 1:  # batching the solver's loop would cost a third of its tracing and compiling
                solved, at_best = solve(problem, z_starts[0])
                solved = jax.tree_util.tree_map(lambda x: x[None], solved)
            else:
                solved, at_solutions = jax.vmap(lambda z: solve(problem, z))(z_starts)
                at_best = jax.tree_util.tree_map(lambda x: x[_best(solved[1])], at_solutions)
            return solved, at_best

        _COMPILED[key] = jax.jit(jax.vmap(solve_starts) if batched else solve_starts).lower(dynamic).compile()
    return _COMPILED[key], dynamic


def _at_solution(problem: _Problem, solution: optx.Solution) -> tuple[Float[Array, " M"], Float[Array, "M N"]]:
    """The residuals r and their Jacobian J at the solution. The Gauss–Newton solvers (lm,
    dogleg, gauss-newton) hold both for their last accepted point, which is the solution: J is
    read from its linearisation, J·(m ⊙ ż) (`_through_jacobian`), at the unit vectors, with no
    render traced or compiled again. BFGS holds only the cost's gradient: r and J are evaluated."""
    f_info = last_accepted(solution.state)
    if isinstance(f_info, optx.FunctionInfo.ResidualJac):
        return f_info.residual, f_info.jac.as_matrix()
    return problem.residuals(solution.value), jax.jacfwd(problem.residuals)(solution.value)


FRAMES = ("eye", "world")


def _is_choice(path: str) -> bool:
    tokens = path.split(".")
    return len(tokens) == 3 and tokens[0] == "lights" and tokens[2] == "frame"


def with_choices(scene: Scene, choices: Mapping[str, str], reference=None) -> Scene:
    """The scene with each `lights.N.frame` in `choices` set, the light's position and spot
    direction re-expressed so that the `reference` camera (default: the scene's) still sees
    the light where it was: the same start, read in the other frame."""
    lights = list(scene.lights)
    view = (reference or scene.camera).view_matrix()
    for path, frame in choices.items():
        index = int(path.split(".")[1])
        k = next((k for k, light in enumerate(lights) if light.index == index), None)
        if k is None or frame not in FRAMES:
            raise SceneError("--free", path, f"needs a GL_LIGHT{index} in the scene and a frame in {FRAMES}")
        light = lights[k]
        if light.frame == frame:
            continue
        model = np.asarray(light.model_matrix)
        change = np.linalg.inv(model) @ (np.linalg.inv(view) if frame == "world" else view) @ model
        lights[k] = dataclasses.replace(
            light, frame=frame, position=change @ np.asarray(light.position),
            spot_direction=change[:3, :3] @ np.asarray(light.spot_direction),
        )
    return dataclasses.replace(scene, lights=tuple(lights))


def _fit_choice(path: str, scenes: list[Scene], targets, free: Sequence[str], **options) -> FitResult:
    """A discrete choice (a light's frame) fitted by fitting every alternative and keeping the
    one that explains the images best."""
    rest = [p for p in free if p != path]
    if not rest:
        raise SceneError("--free", path, "free the light's position with it: its frame changes what the position means")
    results = {}
    for frame in FRAMES:
        hypothesis = [with_choices(s, {path: frame}, reference=scenes[0].camera) for s in scenes]
        results[frame] = fit(hypothesis, targets, rest, **options)
    best = min(results, key=lambda f: results[f].cost)
    r = results[best]
    start = next(light.frame for light in scenes[0].lights if light.index == int(path.split(".")[1]))
    return dataclasses.replace(
        r, values={path: best, **r.values}, stderr={path: np.nan, **r.stderr}, start={path: start, **r.start},
        hypotheses={path: {f: results[f].cost for f in FRAMES}},
    )


@dataclasses.dataclass(frozen=True)
class _Setup:
    """One fit's problem before solving: the residuals, the views they come from, and the start."""

    problem: _Problem
    scenes: list[Scene]
    start_values: dict[str, np.ndarray]
    z_starts: np.ndarray
    eight_bit: bool


def _check_options(solver: str, loss: str, free: Sequence[str], max_steps: int) -> None:
    if solver not in SOLVERS:
        raise SceneError("--solver", "", f"must be one of {', '.join(SOLVERS)}; got {solver!r}")
    if loss not in LOSSES:
        raise SceneError("--loss", "", f"must be one of {', '.join(LOSSES)}; got {loss!r}")
    if not free:
        raise SceneError("--free", "", "name at least one parameter to fit")
    if max_steps < 1:
        raise SceneError("--max-steps", "", f"must be at least 1; got {max_steps}")


def _setup(scenes: Sequence[Scene], targets, masks, free: Sequence[str], models=None, *, include_background: bool,
           loss: str, loss_scale: float, starts: int | None, seed: int) -> _Setup:
    """The residuals of `targets` against the renders of `scenes` (their `models`, when the
    visibility has been traced already), and the starting points."""
    views, images, pixels, sources, eight_bit = [], [], [], [], True
    for k, (s, t, m) in enumerate(zip(scenes, targets, masks)):
        model = models[k] if models is not None else parametrize(s, free)[1].model
        image, is_8bit = _load_target(t, s)
        eight_bit &= is_8bit
        covered = np.asarray(model.renderer.pixel)
        row = np.full(s.camera.height * s.camera.width, len(covered))  # the clear colour's row
        row[covered] = np.arange(len(covered))
        keep = np.ones(row.size, bool) if include_background else row < len(covered)
        if m is not None:
            keep &= np.asarray(m, bool).reshape(-1)
        views.append(model)
        pixels.append(np.flatnonzero(keep))
        sources.append(row[keep])
        images.append(image.reshape(-1, 3)[keep])
    parameters = views[0].parameters
    encode = flatten(parameters)[0]
    start_values = {p.path: np.asarray(p.get(views[0].lighting)) for p in parameters}
    problem = _Problem(tuple(views), tuple(map(jnp.asarray, images)), tuple(map(jnp.asarray, pixels)),
                       tuple(jnp.asarray(s, jnp.int32) for s in sources), tuple(jnp.ones(len(p), jnp.result_type(float)) for p in pixels),
                       jnp.ones(len(encode(start_values)), jnp.result_type(float)), parameters, loss, loss_scale)
    if starts is None:
        starts = 16 if any(map(_stepwise, parameters)) else 8 if any(
            p.path.endswith(".position") and p.transform.size == 3 for p in parameters) else 1
    z_starts = _starts(parameters, scenes, encode(start_values), max(starts, 1), seed)
    return _Setup(problem, list(scenes), start_values, z_starts, eight_bit)


def _optimiser(solver: str, rtol: float, atol: float, report_steps: bool):
    config = (solver, rtol, atol, report_steps)
    return SOLVERS[solver](rtol=rtol, atol=atol, verbose=_log_step if report_steps else False), config


def _sharding(devices, split: bool = True):
    """Arrays split along their first axis among `devices` (a list of JAX devices, or "all"), or
    (`split` false) a copy on each: a one-axis `Mesh` and a `NamedSharding` on it."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(jax.devices() if devices == "all" else list(devices)), ("devices",))
    return NamedSharding(mesh, PartitionSpec("devices") if split else PartitionSpec())


def _shard_pixels(problem: _Problem, devices) -> _Problem:
    """The problem with every view's fitted pixels split evenly among `devices` (padded with
    weight-0 pixels to a multiple of their count) and the rest of it replicated: XLA then
    partitions the renders, the residuals and the Jacobian by pixel."""
    split, whole = _sharding(devices), _sharding(devices, split=False)
    count = split.mesh.devices.size
    problem = problem.padded([-(-len(p) // count) * count for p in problem.pixels])
    put = lambda xs: tuple(jax.device_put(x, split) for x in xs)
    problem = jax.tree_util.tree_map(lambda x: jax.device_put(x, whole) if eqx.is_array(x) else x, problem)
    return dataclasses.replace(problem, targets=put(problem.targets), pixels=put(problem.pixels),
                               sources=put(problem.sources), weights=put(problem.weights))


def fit(
    scene: Scene | str | Sequence,
    target,
    free: Sequence[str],
    solver: str = "lm",
    *,
    mask=None,
    include_background: bool = False,
    loss: str = "linear",
    loss_scale: float = 0.05,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    max_steps: int = 100,
    starts: int | None = None,
    seed: int = 0,
    verbose: bool = False,
    history: bool = False,
    devices=None,
) -> FitResult:
    """Fit the `free` paths of `scene` so that its render matches `target`.

    `scene` and `target` may be lists of equal length (views or lighting conditions sharing the
    free values). Targets are image files (EXR/TIFF/HDR float, PNG 8-bit) or (H, W, 3|4)
    arrays (floats, or uint8 and uint16 read as k/255 and k/65535, as their PNGs would be);
    `mask` (one boolean (H, W) per view) picks the pixels to fit, which by default are those an
    object covers. The residuals are the RGB differences, optionally through a robust
    `loss` ("huber" or "cauchy", with `loss_scale` in colour units).

    `starts`: with a light position free, the fit starts from the scene and `starts − 1` more
    positions spread around the scene (8 by default), all solved at once with vmap, and keeps
    the best. `verbose` prints a line per solver step; `history` keeps the cost per step
    (`FitResult.history`, the best start's); both send each step's cost to the host.

    `devices` (a list of JAX devices, or "all") splits the fitted pixels among them: for images
    too large for one device. The result is the same as on one device, to rounding.
    """
    _check_options(solver, loss, free, max_steps)
    scenes = list(scene) if isinstance(scene, (list, tuple)) else [scene]
    targets = list(target) if isinstance(target, (list, tuple)) else [target]
    masks = list(mask) if isinstance(mask, (list, tuple)) else [mask] * len(scenes)
    if len(scenes) != len(targets):
        raise SceneError("--target", "", f"{len(targets)} targets for {len(scenes)} scenes; give one per scene")
    scenes = [s if isinstance(s, Scene) else load_scene(s) for s in scenes]
    choices = [p for p in free if _is_choice(p)]
    if choices:
        if len(choices) > 1:
            raise SceneError("--free", choices[1], "one frame at a time")
        options = {"solver": solver, "mask": masks, "include_background": include_background, "loss": loss,
                   "loss_scale": loss_scale, "rtol": rtol, "atol": atol, "max_steps": max_steps, "starts": starts,
                   "seed": seed, "verbose": verbose, "history": history, "devices": devices}
        return _fit_choice(choices[0], scenes, targets, free, **options)

    setup = _setup(scenes, targets, masks, free, include_background=include_background, loss=loss,
                   loss_scale=loss_scale, starts=starts, seed=seed)
    searched = _searched(setup.problem)
    if searched and solver not in TRUST_REGION:
        raise SceneError("--solver", solver, f"{searched[0]} is fitted by a search that alternates with a trust-region "
                         f"solve ({' or '.join(TRUST_REGION)}): an undamped step jumps across the spot's cone edge")
    problem = setup.problem if devices is None else _shard_pixels(setup.problem, devices)
    z_starts = jnp.asarray(setup.z_starts, dtype=jnp.result_type(float))
    _LOG.update(costs=[], print=verbose)
    optimiser, config = _optimiser(solver, rtol, atol, verbose or history)
    t0 = time.perf_counter()
    compiled, dynamic = _compiled_solver(problem, z_starts, optimiser, config, max_steps)
    compile_time = time.perf_counter() - t0
    t0 = time.perf_counter()
    (zs, costs, results, steps), at_best = jax.block_until_ready(compiled(dynamic))
    run_time = time.perf_counter() - t0

    intervals, name = {}, solver_name(optimiser)
    if searched:
        _LOG["trials"] = 0
        zs, costs, results, steps, intervals = _search_steps(setup.problem, compiled, dynamic[0], (zs, costs, results, steps))
        at_best = None  # the searches moved the solution
        run_time = time.perf_counter() - t0
        name += f" (the last of its solves, between searches of the values the gradient does not see: {_LOG['trials']} trial points)"
    elif devices is not None:  # the solve's residuals were padded for the devices
        rows = _own_rows(setup.problem, problem)
        at_best = tuple(np.asarray(x)[rows] for x in at_best)
    best = int(_best(costs))
    evaluation = _evaluate(setup.problem, zs[best], z_starts[0], at_best)
    return _finish(setup, float(costs[best]), _pick(results, best), int(steps[best]), evaluation, intervals,
                   name, compile_time, run_time, list(_LOG["costs"]))


TRUST_REGION = ("lm", "dogleg")


def _searched(problem: _Problem) -> list[str]:
    """The free paths the gradient does not fit alone: stepwise values and spot axes."""
    return [p.path for p in problem.parameters
            if _stepwise(p) or (p.slots[0].field, p.slots[0].attr) == ("lights", "spot_direction")]


def _search_steps(problem: _Problem, solve, dynamic: _Problem, solved):
    """What the gradient cannot find: from every start, alternate a search of the stepwise
    values (the rest held) with the solve (all starts at once, through the same compiled
    program); then, from the best, alternate each free spot axis's joint search with its cutoff
    (`_search_cone`) with the solve of the rest, the axis held; last, each stepwise value's
    interval. Returns `solved` at the end, with the best start's result in every row, and the
    intervals."""
    zs, costs, results, steps = solved
    if any(map(_stepwise, problem.parameters)):
        for first in [True] + [False] * (STEP_ROUNDS - 1):
            refined = np.array(zs, dtype=np.float64)
            for k in np.argsort(np.asarray(costs))[:None if first else STEP_KEPT]:
                refined[k] = _refine_steps(problem, refined[k])[0]
            zs, costs, results, steps = jax.block_until_ready(solve((dynamic, jnp.asarray(refined, zs.dtype)))[0])
    best = int(_best(costs))
    zs, costs, results, steps = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x[best], x.shape), (zs, costs, results, steps))
    cones = _cones(problem)
    if cones:
        moving = np.ones(zs.shape[1])
        for direction, *_ in cones:
            moving[direction:direction + 2] = 0
        held = eqx.tree_at(lambda d: d.moving, dynamic, jnp.asarray(moving, zs.dtype))
        searched = dataclasses.replace(problem, moving=held.moving)
        for _ in range(CONE_ROUNDS):
            z, before = np.asarray(zs[0]), float(costs[0])
            for cone in cones:
                z = _search_cone(searched, z, *cone)
            zs, costs, results, steps = jax.block_until_ready(solve((held, jnp.broadcast_to(jnp.asarray(z, zs.dtype), zs.shape)))[0])
            if costs[0] > (1 - CONE_GAIN) * before:
                break
    z, intervals = _refine_steps(problem, zs[0])
    zs = jnp.broadcast_to(jnp.asarray(z, dtype=zs.dtype), zs.shape)
    costs = jnp.broadcast_to(_costs(problem, zs[:1])[0], costs.shape)
    return zs, costs, results, steps, intervals


def _best(costs):
    """The index of the least finite cost (along the last axis)."""
    return jnp.argmin(jnp.where(jnp.isfinite(costs), costs, jnp.inf), axis=-1)


def _pick(results, index):
    """One solve's outcome from a batch of optimistix RESULTS."""
    return jax.tree_util.tree_map(lambda x: x[index], results)


def fit_many(
    scenes: Scene | str | Sequence,
    targets: Sequence,
    free: Sequence[str],
    solver: str = "lm",
    *,
    masks=None,
    include_background: bool = False,
    loss: str = "linear",
    loss_scale: float = 0.05,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    max_steps: int = 100,
    starts: int | None = None,
    seed: int = 0,
    devices=None,
) -> list[FitResult]:
    """Independent fits of the same `free` paths, one per target, solved together in one
    compiled program (vmap over the fits, and over each fit's starts): `scenes` is one scene
    for every target, or one scene per target, all of the same structure (the same objects,
    lights and image size; values and geometry may differ). Each result is what `fit` gives
    for that scene and target alone.

    `devices` (a list of JAX devices, or "all") splits the fits among them.
    """
    _check_options(solver, loss, free, max_steps)
    targets = list(targets)
    scenes = list(scenes) if isinstance(scenes, (list, tuple)) else [scenes] * len(targets)
    masks = list(masks) if isinstance(masks, (list, tuple)) else [masks] * len(targets)
    if len(scenes) != len(targets) or len(masks) != len(targets):
        raise SceneError("fit_many", "", f"{len(targets)} targets for {len(scenes)} scenes and {len(masks)} masks; "
                         "give one scene (or one per target) and one mask (or one per target)")
    for path in free:
        if _is_choice(path):
            raise SceneError("--free", path, "fit_many fits continuous values; fit a light's frame with fit")
    loaded = {id(s): s if isinstance(s, Scene) else load_scene(s) for s in scenes}
    models = {k: parametrize(s, free)[1].model for k, s in loaded.items()}  # one visibility per distinct scene
    setups = [_setup([loaded[id(s)]], [t], [m], free, [models[id(s)]], include_background=include_background,
                     loss=loss, loss_scale=loss_scale, starts=starts, seed=seed) for s, t, m in zip(scenes, targets, masks)]
    searched = _searched(setups[0].problem) if setups else []
    if searched:
        raise SceneError("--free", searched[0], "is fitted by a search that fit_many does not batch; use fit")
    problems, batch = _stacked([s.problem for s in setups], devices)
    z_starts = jnp.asarray(np.stack([setups[min(k, len(setups) - 1)].z_starts for k in range(batch)]),
                           dtype=jnp.result_type(float))
    if devices is not None:
        z_starts = jax.device_put(z_starts, _sharding(devices))
    optimiser, config = _optimiser(solver, rtol, atol, False)
    t0 = time.perf_counter()
    compiled, dynamic = _compiled_solver(problems, z_starts, optimiser, config, max_steps, batched=True)
    compile_time = time.perf_counter() - t0
    t0 = time.perf_counter()
    (zs, costs, results, steps), at_bests = jax.block_until_ready(compiled(dynamic))
    bests = np.asarray(_best(costs))
    evaluations = jax.device_get(_evaluate_batch(problems, zs[np.arange(batch), bests], z_starts[:, 0], at_bests))
    costs, steps = jax.device_get((costs, steps))
    run_time = (time.perf_counter() - t0) / len(setups)
    return [
        _finish(setup, float(costs[k, bests[k]]), _pick(results, (k, bests[k])), int(steps[k, bests[k]]),
                _unpadded(evaluations, k, setup.problem, problems), {}, solver_name(optimiser),
                compile_time, run_time, [])
        for k, setup in enumerate(setups)
    ]


def _stacked(problems: Sequence[_Problem], devices) -> tuple[_Problem, int]:
    """The problems as one with a leading batch axis (pixels padded to equal counts, the batch
    to a multiple of the devices' count by repeating the last), split among `devices`."""
    sizes = [max(len(p.pixels[v]) for p in problems) for v in range(len(problems[0].pixels))]
    parts = [eqx.partition(p.padded(sizes), eqx.is_array) for p in problems]
    if any(static != parts[0][1] for _, static in parts):
        raise SceneError("fit_many", "", "the scenes differ in structure (objects, lights, image size or free paths); "
                         "fit_many needs scenes that differ only in values and geometry")
    count = 1 if devices is None else _sharding(devices).mesh.devices.size
    batch = -(-len(parts) // count) * count
    dynamic = [parts[min(k, len(parts) - 1)][0] for k in range(batch)]
    place = jnp.asarray if devices is None else functools.partial(jax.device_put, device=_sharding(devices))
    stacked = jax.tree_util.tree_map(lambda *xs: place(np.stack(xs)), *dynamic)
    return eqx.combine(stacked, parts[0][1]), batch


class _Evaluation(eqx.Module):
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


def _evaluation(problem: _Problem, z, z0, at_z=None) -> _Evaluation:
    """The `_Evaluation` at z; `at_z`: the residuals and Jacobian there, when already known."""
    residual, jacobian = at_z if at_z is not None else (problem.residuals(z), jax.jacfwd(problem.residuals)(z))
    clamped = 0
    for model in problem.models:
        r = model.renderer
        for front, back in shade_objects(model.with_params(problem.decode(z)), r.view, r.light_slots, r.points):
            clamped += jnp.sum(front[:, :3] >= 1.0) + jnp.sum(back[:, :3] >= 1.0)
    in_units = lambda z: jnp.concatenate([jnp.ravel(v) for v in problem.decode(z).values()])
    values = problem.decode(z)
    return _Evaluation(residual, problem.residuals(z0), tuple(problem.renders(z)),
                       jacobian, jax.jacfwd(in_units)(z), clamped, values,
                       problem.models[0].with_params(values))


# Programs that run once per fit: XLA's backend optimisations (LLVM -O3) would cost them more
# compile time (about 0.2 s of the evaluation's 0.7 s in a fresh process) than they save in
# their one run.
RUN_ONCE = {"xla_backend_optimization_level": 0}
_evaluate = eqx.filter_jit(_evaluation, compiler_options=RUN_ONCE)


@eqx.filter_jit(compiler_options=RUN_ONCE)
def _evaluate_batch(problems: _Problem, zs, z0s, at_zs) -> _Evaluation:
    dynamic, static = eqx.partition(problems, eqx.is_array)
    return jax.vmap(lambda d, z, z0, at_z: _evaluation(eqx.combine(d, static), z, z0, at_z))(dynamic, zs, z0s, at_zs)


def _own_rows(problem: _Problem, padded: _Problem) -> np.ndarray:
    """Which residuals of `padded` (`problem.padded(...)`, or one fit of a batch of them) are
    `problem`'s own, in order."""
    rows, offset = [], 0
    for own, pad in zip(problem.pixels, padded.pixels):
        rows.append(np.arange(offset, offset + 3 * len(own)))
        offset += 3 * pad.shape[-1]
    return np.concatenate(rows)


def _unpadded(evaluation: _Evaluation, k: int, problem: _Problem, padded: _Problem) -> _Evaluation:
    """Fit k's evaluation in a batch of padded problems, cut to `problem`'s own residuals."""
    rows = _own_rows(problem, padded)
    pick = lambda tree: jax.tree_util.tree_map(lambda x: x[k], tree)
    return _Evaluation(
        evaluation.residual[k, rows], evaluation.start_residual[k, rows],
        tuple(r[k, :len(own)] for r, own in zip(evaluation.renders, problem.pixels)),
        evaluation.jacobian[k, rows], evaluation.units[k], evaluation.clamped[k], pick(evaluation.values),
        pick(evaluation.lighting),
    )



def _verdict(outcome, name: str, residual: np.ndarray, jacobian: np.ndarray) -> tuple[bool, str]:
    """Whether the solve converged, and why it stopped, in words.

    A solve that ran to `max_steps` is converged all the same when it is stationary: when a full
    Gauss–Newton step δ = J⁺r, here in float64, would lower the cost by ½‖Jδ‖² ≤ `least_decrease`
    (BFGS has no such test of its own; the Gauss–Newton solvers' is `StopWhenStationary`'s)."""
    if outcome == optx.RESULTS.successful:
        return True, name
    if outcome != optx.RESULTS.nonlinear_max_steps_reached:
        return False, f"{name} ({optx.RESULTS[outcome]})"
    step = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
    predicted, cost = 0.5 * float(np.sum((jacobian @ step) ** 2)), 0.5 * float(residual @ residual)
    threshold = least_decrease(cost, *jacobian.shape)
    length = np.sqrt(STATIONARY * predicted / threshold) if predicted > 0 else 0.0  # in standard errors
    if predicted <= threshold:
        return True, (f"{name} (stopped at max_steps, stationary: a Gauss-Newton step would move the values by "
                      f"{length:.2g} standard errors)")
    return False, (f"{name} (max_steps reached while the cost still falls: a Gauss-Newton step would move the "
                   f"values by {length:.2g} standard errors; raise max_steps)")


def _finish(setup: _Setup, cost: float, outcome, num_steps: int, evaluation: _Evaluation, intervals: dict,
            name: str, compile_time: float, run_time: float, history: list[float]) -> FitResult:
    """The FitResult of a solve whose solution's `evaluation` is given: values, standard errors,
    identifiability and image quality."""
    problem = setup.problem
    # in the order of the free paths, as D's rows are: a dict comes back from jit with its keys sorted
    values = {p.path: np.asarray(evaluation.values[p.path]) for p in problem.parameters}
    r0 = np.asarray(evaluation.start_residual, dtype=np.float64)
    jacobian = np.asarray(evaluation.jacobian, dtype=np.float64)
    residual = np.asarray(evaluation.residual, dtype=np.float64)
    converged, message = _verdict(outcome, name, residual, jacobian)
    D = np.asarray(evaluation.units, dtype=np.float64)
    stderr, entangled = _uncertainty(problem, residual, jacobian, D, values, setup.eight_bit, setup.scenes[0])
    intervals = {path: _widened(problem, path, interval, stderr) for path, interval in intervals.items()}
    for path, ((low, high), why) in intervals.items():
        values[path] = np.asarray((low + high) / 2)
        stderr[path] = np.asarray((high - low) / (2 * np.sqrt(3.0)))
        entangled.append(f"{path} changes the image only in steps, as the cone passes a vertex: it lies in "
                         f"{_interval_text(low, high)}{why}, reported as its middle ± a uniform error")
    intervals = {path: interval for path, (interval, _) in intervals.items()}
    fitted_scene = setup.scenes[0].with_lighting(evaluation.lighting)
    psnr, ssim, saturated = _quality(setup, evaluation, residual, jacobian)
    return FitResult(
        scene=fitted_scene,
        values=values,
        stderr=stderr,
        start=setup.start_values,
        converged=converged,
        message=message,
        num_steps=num_steps,
        cost=cost,
        start_cost=float(0.5 * r0 @ r0),
        residuals=int(sum(t.size for t in problem.targets)),
        starts=len(setup.z_starts),
        compile_time=compile_time,
        run_time=run_time,
        psnr=psnr,
        ssim=ssim,
        saturated=saturated,
        entangled=entangled,
        eight_bit=setup.eight_bit,
        history=history,
        intervals=intervals,
    )


def _widened(problem: _Problem, path: str, interval: tuple[float, float], stderr: dict):
    """A cutoff's interval, found with its spot's axis as fitted, widened on each side by three
    standard errors of the axis's angle when the axis is free too: turning the axis by α moves
    the cone's edge by at most α, and the cutoff that keeps it in place with it. Also the words
    that say so (empty when the axis is held)."""
    light = next(p.slots[0].index for p in problem.parameters if p.path == path)
    axis = _light_unknowns(problem).get((light, "spot_direction"))
    if axis is None:
        return interval, ""
    angle = 3 * np.degrees(np.sqrt(np.sum(np.square(stderr[axis[1].path]))))
    return (interval[0] - angle, interval[1] + angle), (
        f" ({_interval_text(*interval)} with the axis as fitted, widened by 3 of its standard errors, {angle:.2g}°)")


def _interval_text(low: float, high: float) -> str:
    """(low, high] with the fewest significant digits (4 at least) that tell its ends apart."""
    digits = next((d for d in range(4, 10) if f"{low:.{d}g}" != f"{high:.{d}g}"), 10)
    return f"({low:.{digits}g}, {high:.{digits}g}]"


def _uncertainty(problem: _Problem, r: Float[np.ndarray, " M"], jacobian: Float[np.ndarray, "M N"],
                 D: Float[np.ndarray, "K N"], values: dict[str, np.ndarray], eight_bit: bool, scene: Scene):
    """Standard errors from σ²(JᵀJ)⁻¹ (σ² = Σr²/(m − n)), mapped to the file's units through the
    reparameterisation's Jacobian D: Σ = D·Σ_z·Dᵀ.

    On 8-bit targets the rounding error is not white noise: a region whose pixels all round to
    the same value has errors that move together, and no number of its pixels averages them out.
    So the rounding errors e are modelled as fully correlated inside each connected region of
    equal 8-bit value (per channel) and independent between regions, each of variance q²/12
    (q = 1/255); the unknowns move by J⁺e, which adds (q²/12)·Σ_regions (J⁺1_region)(J⁺1_region)ᵀ.

    Where the solver stopped short of the optimum (a tolerance met along a weakly determined
    direction, or float32 rounding in the residuals), the Gauss–Newton step δ = J⁺r that would
    remain is added too, as δδᵀ: a noise-free fit is then not claimed to be exact.
    """
    owners = [p for p in problem.parameters for _ in range(p.transform.size)]
    stepwise = np.array([_stepwise(p) for p in owners])
    J = jacobian * ~stepwise  # stepwise values' errors are their steps
    m, n = J.shape
    JtJ = J.T @ J
    sigma2 = float(r @ r) / max(m - n, 1)
    cov = sigma2 * np.linalg.pinv(JtJ, rcond=1e-12, hermitian=True)
    pseudo_inverse = np.linalg.pinv(J)
    step = pseudo_inverse @ r
    cov = cov + np.outer(step, step)
    if eight_bit:
        regions = _equal_value_regions(problem)
        moved = np.zeros((regions.max() + 1, n))
        np.add.at(moved, regions, pseudo_inverse.T)
        cov = cov + (QUANTUM**2 / 12) * moved.T @ moved
    undetermined, entangled = _identifiability(JtJ, owners, scene)
    cov[undetermined, :] = cov[:, undetermined] = 0.0
    variance = np.einsum("ij,jk,ik->i", D, cov, D)
    variance[np.abs(D[:, undetermined]).sum(axis=1) > 0] = np.inf
    stderr, offset = {}, 0
    for path, value in values.items():
        size = int(np.size(value))
        stderr[path] = np.sqrt(np.maximum(variance[offset:offset + size], 0.0)).reshape(np.shape(value))
        offset += size
    return stderr, entangled


def _equal_value_regions(problem: _Problem) -> np.ndarray:
    """For each residual (view, pixel, channel), a label of its connected region of equal 8-bit
    target value within that view and channel."""
    from skimage.measure import label

    labels, first = [], 0
    for model, target, pixels in zip(problem.models, problem.targets, problem.pixels):
        height, width = model.renderer.shape
        full = np.full((height * width, 3), -1, np.int64)
        full[np.asarray(pixels)] = np.round(255 * np.asarray(target))
        per_channel = []
        for c in range(3):
            regions = label(full[:, c].reshape(height, width), background=-1, connectivity=1).reshape(-1)
            per_channel.append(regions[np.asarray(pixels)] + first)
            first += int(regions.max()) + 1
        labels.append(np.stack(per_channel, axis=1).ravel())
    return np.concatenate(labels)


def _identifiability(JtJ: np.ndarray, owners: Sequence[Parameter], scene: Scene) -> tuple[np.ndarray, list[str]]:
    """Unknowns the images do not determine, and why in words: a value with no effect on any
    fitted pixel, or a combination of values whose effects cancel (an eigenvector of the
    column-normalised JᵀJ whose eigenvalue is under 1e-6 of the largest)."""
    norms = np.sqrt(np.diag(JtJ))
    dead = (norms <= 1e-12 * max(norms.max(), 1e-300)) & ~np.array([_stepwise(p) for p in owners])
    messages = [f"{path} does not change any fitted pixel (hidden, outside a spot, saturated, or multiplied by zero)"
                for path in dict.fromkeys(owners[i].path for i in np.flatnonzero(dead))]
    live = np.flatnonzero(norms > 1e-12 * max(norms.max(), 1e-300))
    undetermined = set(np.flatnonzero(dead))
    if len(live) > 1:
        normalised = JtJ[np.ix_(live, live)] / np.outer(norms[live], norms[live])
        eigenvalues, vectors = np.linalg.eigh(normalised)
        for value, vector in zip(eigenvalues, vectors.T):
            if value > 1e-6 * eigenvalues[-1]:
                break
            involved = live[np.abs(vector) > 0.2]
            undetermined |= set(involved)
            paths = list(dict.fromkeys(owners[i].path for i in involved))
            messages.append(_explain(paths, [owners[i] for i in involved], scene))
    return np.array(sorted(undetermined), dtype=int), list(dict.fromkeys(messages))


def _explain(paths: list[str], owners: list[Parameter], scene: Scene) -> str:
    groups = {p.group for p in owners}
    terms = {p.split(".")[-1] for p in paths}
    if all(g.endswith("attenuation") for g in groups):
        light = scene.lights[[f"GL_LIGHT{l.index} attenuation" for l in scene.lights].index(next(iter(groups)))]
        centre, radius = scene_scale(scene)
        distance = np.linalg.norm(light.position[:3] / light.position[3] - centre) if not light.directional else np.inf
        return (f"{' and '.join(paths)} cannot be separated: the light is {distance:.3g} units from objects "
                f"{2 * radius:.3g} across, so 1/(k0 + k1·d + k2·d²) barely changes over them and only its value "
                "there is determined; fix all but one, or move the light closer")
    if all(g.endswith("colours") or g == "light model ambient" for g in groups) and len(groups) > 1 and len(terms) <= 2:
        return (f"{' and '.join(paths)} appear only as a product (GL multiplies light and material colours "
                "channel by channel); fix one of them")
    return (f"{' and '.join(paths)} change the image in the same way, so the images do not tell them apart; "
            "fix all but one, or add a view or a light that separates them")


def _quality(setup: _Setup, evaluation: _Evaluation, residual: np.ndarray, jacobian: np.ndarray):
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
    ssim = float(structural_similarity(full_target.reshape(shape), full_fit.reshape(shape), data_range=1.0, channel_axis=-1))
    stuck = int(np.sum((np.abs(residual) > QUANTUM / 2) & ~np.any(jacobian != 0, axis=1)))
    return psnr, ssim, {"clamped": int(evaluation.clamped), "stuck": stuck}


def plot_fit(result: FitResult, target, path, force: bool = False):
    """A figure of the first view: target, fitted render, signed residual (RGB mean, diverging)
    and the cost per step; written atomically like every output."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ._io import _replace_atomically
    from ._render import render

    fitted = render(result.scene)[..., :3]
    target = _load_target(target, result.scene)[0]
    residual = (fitted - target).mean(axis=-1)
    limit = max(float(np.abs(residual).max()), 1e-12)
    figure, axes = plt.subplots(1, 4, figsize=(16, 4.2))
    for ax, image, title in zip(axes[:2], (target, fitted), ("target", "fit")):
        ax.imshow(np.clip(image, 0, 1))
        ax.set_title(title)
        ax.axis("off")
    shown = axes[2].imshow(residual, cmap="RdBu_r", vmin=-limit, vmax=limit)
    axes[2].set_title("fit − target (RGB mean)")
    axes[2].axis("off")
    figure.colorbar(shown, ax=axes[2], fraction=0.046)
    axes[3].semilogy(np.arange(1, len(result.history) + 1), np.maximum(result.history, 1e-30), marker=".")
    axes[3].set_xlabel("step")
    axes[3].set_ylabel("cost ½Σr²")
    axes[3].set_title(f"{result.num_steps} steps, PSNR {result.psnr:.1f} dB")
    figure.tight_layout()
    try:
        return _replace_atomically(pathlib.Path(path), force, lambda t: figure.savefig(t, dpi=90, format="png"))
    finally:
        plt.close(figure)
