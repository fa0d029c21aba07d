"""What the gradient does not find: the intervals of stepwise values (spot cutoffs), the joint
search of a spot's axis and cutoff, and the starting points of a multi-start fit."""

import dataclasses
import functools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _lights, _safe
from .._compile import cached
from .._image import Renderer
from .._params import Parameter
from .._transforms import Interval
from ._evaluation import RUN_ONCE
from ._problem import Problem, light_unknowns
from ._solve import Solved


class Trials:
    """How many points the searches have priced (each one a render)."""

    def __init__(self):
        self.count = 0


STEP_ROUNDS = 4  # the most searches of the stepwise values, each after a solve


def _cone_angles(problem: Problem, z, parameter: Parameter) -> np.ndarray:
    """The angles (degrees) between a spot's axis and the direction from the light to each point
    it lights, at the values z: the cutoffs at which the image changes."""
    return np.asarray(cached("cone angles", _angles, (problem, z, parameter.slots[0].index), RUN_ONCE))


def _angles(problem: Problem, z, k: int):
    angles = []
    for model in problem.models:
        light = model.with_params(problem.decode(z)).lights[k].in_eye_space(model.renderer.view)
        axis = light.spot_direction / jnp.linalg.norm(light.spot_direction)
        for slots, points in zip(model.renderer.light_slots, model.renderer.points):
            if k in slots:
                direction = jnp.stack(_lights.direction(light, _safe.components(points.position)), axis=-1)
                angles.append(jnp.degrees(jnp.arccos(jnp.clip(-direction @ axis, -1.0, 1.0))))
    return jnp.concatenate(angles) if angles else jnp.zeros(0)


def place_steps(problem: Problem, z_starts: np.ndarray, trials: Trials) -> np.ndarray:
    """The starts (S, N), each one's stepwise values (spot cutoffs) at the middles of the
    intervals where the cost at the first start is least (`_refine_steps`): what the starts'
    solves then fit is lit by the cone the image shows."""
    if not any(p.stepwise for p in problem.parameters):
        return z_starts
    z = _refine_steps(problem, z_starts[0], trials)[0]
    steps = np.concatenate([np.full(p.transform.size, p.stepwise) for p in problem.parameters])
    placed = np.array(z_starts)
    placed[:, steps] = z[steps]
    return placed


def _refine_steps(problem: Problem, z, trials: Trials) -> tuple[np.ndarray, dict, float | None]:
    """Each stepwise value moved to the middle of the interval, between two consecutive cone
    angles, where the cost is least, that interval, and the cost there (None where there is no
    stepwise value). With the other values fixed the image is the same all through an interval,
    so one trial point prices it: the search is over the intervals, coarse to fine, the middles
    of COARSE of them spread over the bracket (at first, all the intervals), then the bracket
    narrowed to the best one's neighbours, until every interval in it is priced; each level is
    one batch of renders."""
    intervals, offset, cost = {}, 0, None
    z = np.asarray(z, dtype=np.float64)
    for p in problem.parameters:
        if p.stepwise:
            t = p.transform
            events = np.unique(np.clip(_cone_angles(problem, jnp.asarray(z, jnp.result_type(float)), p), t.low, t.high))
            edges = np.unique(np.concatenate([[t.low], events, [t.high]]))
            price = functools.partial(_interval_costs, problem, z, offset, t, edges, trials)
            lo, hi = 0, len(edges) - 2
            while True:
                which = np.unique(np.linspace(lo, hi, min(COARSE, hi - lo + 1)).round().astype(int))
                costs = price(which)
                k = int(np.argmin(costs))
                if len(which) == hi - lo + 1:
                    break
                lo, hi = which[max(k - 1, 0)], which[min(k + 1, len(which) - 1)]
            low, high = _same_cost_run(price, which, costs, k, len(edges) - 1)
            intervals[p.path], cost = (float(edges[low]), float(edges[high + 1])), float(costs[k])
            z[offset] = t.encode(sum(intervals[p.path]) / 2)[0]
        offset += p.transform.size
    return z, intervals, cost


def _inside(problem: Problem, z, intervals: dict) -> bool:
    """Whether each stepwise value at z lies in its interval of `intervals`."""
    offset, inside = 0, True
    for p in problem.parameters:
        if p.path in intervals:
            low, high = intervals[p.path]
            inside &= low < float(p.transform.decode(jnp.asarray(z[offset : offset + 1]))) <= high
        offset += p.transform.size
    return bool(inside)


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
        which, costs = (
            (np.concatenate([more, which]), np.concatenate([extra, costs]))
            if left
            else (np.concatenate([which, more]), np.concatenate([costs, extra]))
        )
        k, low, high = (k + len(more), low + len(more), high + len(more)) if left else (k, low, high)


COARSE = 64  # the intervals a level of the search prices: one batch, always of this many rows


def _interval_costs(problem: Problem, z, offset: int, t, edges, trials: Trials, which) -> np.ndarray:
    """The cost with the stepwise unknown at `offset` in the middle of each interval `which`."""
    candidates = np.tile(z, (len(which), 1))
    candidates[:, offset] = t.encode((edges[which] + edges[which + 1]) / 2)
    return _batched(_costs, problem, candidates, trials, COARSE)


def _batched(function, problem: Problem, candidates: np.ndarray, trials: Trials, rows: int | None = None):
    """`function(problem, rows)` at the rows of `candidates`, as one batch padded to `rows`
    rows (default: the next power of two): few shapes, few compilations."""
    padded = rows or int(2 ** np.ceil(np.log2(len(candidates))))
    trials.count += len(candidates)
    rows = np.concatenate([candidates, np.repeat(candidates[-1:], padded - len(candidates), axis=0)])
    out = function(problem, jnp.asarray(rows, dtype=jnp.result_type(float)))
    return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=np.float64)[: len(candidates)], out)


def _costs(problem: Problem, zs):
    """The cost at each row of zs, by a program compiled once per structure."""
    return cached("costs", _costs_of, (problem, zs))


def _costs_of(problem: Problem, zs):
    return jax.vmap(lambda z: 0.5 * jnp.sum(problem(z) ** 2))(zs)


EXPLORED_PIXELS = 512  # per view, at least, in a multi-start fit's exploration
EXPLORE_STEPS = 8  # its solver steps at most


def coarse(problems: Sequence[Problem], least: int = EXPLORED_PIXELS) -> list[Problem]:
    """The multi-start exploration's problems: each on a grid of every s-th row and column of
    each view's fitted pixels, s the largest that keeps `least` of them (`_grid`), its renderers
    restricted to the covered pixels some problem's grid shows and the points they read (the
    same pixels and points for all, so that a batch of fits stacks). The grid still shows every
    highlight and shadow larger than s, so its optimum lies in the full problem's basin; and its
    solves light only the points its pixels read (their triangles' vertices, or, lit per pixel,
    the pixels themselves), not the whole mesh: a finely tessellated mesh's steps cost less too."""
    grids = [_grid(p, least) for p in problems]
    views = [_restricted(grids, v) for v in range(len(problems[0].models))]
    return [
        dataclasses.replace(
            g,
            models=tuple(dataclasses.replace(m, renderer=view[k][0]) for m, view in zip(g.models, views)),
            sources=tuple(view[k][1] for view in views),
        )
        for k, g in enumerate(grids)
    ]


def _restricted(problems: Sequence[Problem], v: int) -> list[tuple[Renderer, jax.Array]]:
    """For each problem, view v's renderer restricted to the covered pixels any of them fits and
    the points those read (`Renderer.restricted`), and its sources renumbered to match."""
    renderers = [p.models[v].renderer for p in problems]
    sources = [np.asarray(p.sources[v]) for p in problems]
    rows = np.unique(np.concatenate([s[s < len(r.pixel)] for s, r in zip(sources, renderers)]))  # not the clear row
    points = np.unique(np.concatenate([r.read_points(rows) for r in renderers]))
    return [
        (r.restricted(rows, points), jax.device_put(np.searchsorted(rows, s).astype(np.int32)))
        for r, s in zip(renderers, sources)
    ]


def _grid(problem: Problem, least: int) -> Problem:
    """The problem on every s-th row and column of each view's fitted pixels, s the largest that
    keeps `least` of them."""
    views = []
    for model, *arrays in zip(problem.models, problem.targets, problem.pixels, problem.sources, problem.weights):
        pixels = np.asarray(arrays[1])
        stride = max(1, int(np.sqrt(len(pixels) / least)))
        y, x = np.divmod(pixels, model.renderer.shape[1])
        keep = np.flatnonzero((y % stride == 0) & (x % stride == 0))
        views.append([jax.device_put(np.asarray(a)[keep]) for a in arrays])
    targets, pixels, sources, weights = map(tuple, zip(*views))
    return dataclasses.replace(problem, targets=targets, pixels=pixels, sources=sources, weights=weights)


@eqx.filter_jit
def _profiled_costs(problem: Problem, zs):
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
CONE_STEPS = (
    0.02,
    0.5,
    1e-5,
)  # first direction step (tangent units ≈ radians), first cutoff step (degrees), last direction step


def _cones(problem: Problem) -> list[tuple[int, int | None, Interval | None]]:
    """For each light whose spot direction is free: where its two unknowns start in z, and where
    its cutoff's does with the cutoff's transform (None, None when the cutoff is held)."""
    unknowns = light_unknowns(problem)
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


def _search_cone(
    problem: Problem, z, trials: Trials, direction: int, cutoff: int | None, t: Interval | None
) -> np.ndarray:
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
        candidates[:, direction : direction + 2] += moves[:, :2]
        if t is not None:
            value = float(t.decode(jnp.asarray(z[cutoff : cutoff + 1])))
            candidates[:, cutoff] = t.encode(value + moves[:, 2])
        costs, stepped = _batched(_profiled_costs, problem, candidates, trials)
        best = int(np.argmin(costs))
        if costs[best] < costs[centre]:
            z, misses = stepped[best], 0
        else:
            misses += 1
            if misses == CONE_TURNS:
                h, misses = h / 2, 0
    return z


TRUST_REGION = {"lm": "LevenbergMarquardt", "dogleg": "Dogleg"}  # the names, and their solvers' classes


def searched_paths(problem: Problem) -> list[str]:
    """The free paths the gradient does not fit alone: stepwise values and spot axes."""
    return [
        p.path for p in problem.parameters if p.stepwise or (p.target.kind, p.target.key) == ("light", "spot_direction")
    ]


def search_and_solve(problem: Problem, solve, dynamic: Problem, solved: Solved, trials: Trials) -> tuple[Solved, dict]:
    """What the gradient cannot find, from the solve of one start (`solved`): alternate a search
    of the stepwise values (the rest held: `_refine_steps`) with the solve of the rest
    (`solve(dynamic, starts)`, the compiled program's `Solved` on the host, of `dynamic`, the
    arrays of `problem`, or of that problem with other unknowns held), until a search leaves
    every stepwise value in the interval it was in; then alternate each free spot axis's joint
    search with its cutoff (`_search_cone`) with the solve of the rest, the axis held; last,
    each stepwise value's interval. Returns the `Solved` at the end, its steps those of all its
    solves, and the intervals."""
    steps, found = np.asarray(solved.steps), None
    if any(p.stepwise for p in problem.parameters):
        for _ in range(STEP_ROUNDS):
            z = np.asarray(solved.z[0])
            found = _refine_steps(problem, z, trials)
            if _inside(problem, z, found[1]):
                break
            solved = solve(dynamic, np.asarray(found[0][None], solved.z.dtype))
            steps, found = steps + solved.steps, None
    cones = _cones(problem)
    if cones:
        moving = np.ones(solved.z.shape[1])
        for direction, *_ in cones:
            moving[direction : direction + 2] = 0
        held = eqx.tree_at(lambda d: d.moving, dynamic, jnp.asarray(moving, solved.z.dtype))
        searched = dataclasses.replace(problem, moving=held.moving)
        for _ in range(CONE_ROUNDS):
            z, before = np.asarray(solved.z[0]), float(solved.cost[0])
            for cone in cones:
                z = _search_cone(searched, z, trials, *cone)
            solved = solve(held, np.asarray(z[None], solved.z.dtype))
            steps = steps + solved.steps
            if solved.cost[0] > (1 - CONE_GAIN) * before:
                break
        found = None
    z, intervals, cost = found or _refine_steps(problem, solved.z[0], trials)
    cost = np.asarray(solved.cost if cost is None else [cost], solved.cost.dtype)
    # a search that left each value in its interval left the image, and the last solve's residuals and Jacobian
    at_solution = solved.at_solution if found is not None else None
    return Solved(np.asarray(z[None], solved.z.dtype), cost, solved.result, steps, at_solution), intervals
