"""Explaining a difference: which one group of lighting values, changed alone, turns a scene's
render into a target image — every candidate group fitted at once in one compiled program, and
ranked by the Bayesian information criterion so that a bigger group does not win by its freedom;
when no group alone explains it, pairs of the groups that explained most, in a second program."""

import dataclasses
import pathlib
from collections.abc import Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._compile import PROGRAMS, structure
from ._errors import ArgumentError
from ._fit import FRAMES
from ._image import prepare
from ._params import ImageModel, Parameter, flatten, parse, resolve
from ._plain import fields
from ._scene import Scene, keys, load_scene
from ._state import to_jax
from ._target import QUANTUM, decoded, decoded_slope, equal_value_regions, read_target, rounding_variance
from ._transforms import NonNegative, UnitVector

GOOD_REDUCTION = 0.98
GOOD_EVIDENCE = 10.0
SMALL = 100
PAIRED = 3  # pairs tried: each of the groups that removed the most cost alone, this many, with every other
LEFT_OVER = 4.0  # pairs are tried after a good single group that leaves σ̂² over this many times the rounding's
NEAR_BOUND = 2.0  # a fitted value within this many standard errors of a bound is written as the bound


@dataclasses.dataclass(frozen=True)
class Explanation:
    """One candidate group (or a pair of them, `groups`) fitted alone from the scene's values.

    `values` and `before` map the group's paths to the fitted and the scene's values (a frame
    as "eye" or "world"), `stderr` to the fitted values' standard errors (see `explain`; none for
    a frame); `cost` and `start_cost` are ½Σr² over the fitted residuals
    (`residuals` of them) after and before; `cost_reduction` = 1 − cost/start_cost, clipped to
    [0, 1]. `bic` = n·log(2·cost/n) + k·log n for k unknowns; `evidence` = BIC(no change) − bic,
    how strongly the change beats leaving the scene as it is. `good`: the group explains the
    difference (see `explain`). `gl`: the change as GL calls, one per value that moved, each
    value written as a person would: at a bound when it lies within 2 standard errors of it, else
    rounded to its standard error's leading digit (at most 4 significant digits).
    """

    group: str
    groups: tuple[str, ...]
    values: dict[str, np.ndarray | str]
    before: dict[str, np.ndarray | str]
    stderr: dict[str, np.ndarray]
    cost_reduction: float
    cost: float
    start_cost: float
    residuals: int
    unknowns: int
    bic: float
    evidence: float
    good: bool
    converged: bool
    gl: tuple[str, ...]

    def to_dict(self) -> dict:
        """The explanation as JSON data."""
        return fields(self, None)


@dataclasses.dataclass(frozen=True)
class _Group:
    name: str
    paths: tuple[str, ...]
    frames: tuple[int, ...] = ()  # a frame group: these GL lights' frames flipped, with no unknowns
    parts: tuple[str, ...] = ()  # a pair's two groups


def _pairs(ranked: Sequence[_Group], first: int, order: Sequence[_Group]) -> list[_Group]:
    """The pairs of the `ranked` groups with at least one of the `first` in them, each named and
    laid out in `order`: as many for every ranking, so that pairs have one structure."""
    pairs = []
    for i, one in enumerate(ranked[:first]):
        for other in ranked[i + 1 :]:
            a, b = sorted((one, other), key=order.index)
            pairs.append(_Group(f"{a.name} + {b.name}", a.paths + b.paths, a.frames + b.frames, (a.name, b.name)))
    return pairs


def candidate_groups(scene: Scene) -> list[_Group]:
    """Per light: its position, colours, attenuation (positional lights), spot direction and
    exponent (spots; the cutoff changes the image only in steps and is left to `fit`) and its
    frame; per object: its material colours and its shininess (and the back material's under
    two-sided lighting when a back value is set); the light model's ambient."""
    groups = []
    for light in scene.lights:
        at = f"lights.{light.index}"
        groups.append(_Group(f"{at} position", (f"{at}.position",)))
        groups.append(_Group(f"{at} colours", tuple(f"{at}.{c}" for c in keys.LIGHT_COLOURS)))
        if not light.directional:
            groups.append(_Group(f"{at} attenuation", tuple(f"{at}.{k}" for k in keys.ATTENUATIONS)))
        if light.spot:
            groups.append(_Group(f"{at} spot", (f"{at}.spot_direction", f"{at}.spot_exponent")))
        if _frame_start(scene, light.index) is not None:
            groups.append(_Group(f"{at} frame", (), frames=(light.index,)))
    for obj in scene.objects:
        sides = ["material"] + (["back_material"] if scene.light_model.two_side and obj.back_keys else [])
        for side in sides:
            at = f"objects.{obj.name}" + ("" if side == "material" else " back_material")
            base = f"objects.{obj.name}.{side}"
            groups.append(_Group(f"{at} colours", tuple(f"{base}.{c}" for c in keys.MATERIAL_COLOURS)))
            groups.append(_Group(f"{at} shininess", (f"{base}.shininess",)))
    groups.append(_Group("light_model ambient", ("light_model.ambient",)))
    return groups


def _frame_start(scene: Scene, index: int) -> dict[str, np.ndarray] | None:
    """The position (and spot direction), in the light's own frame, that show the same image as
    the light's numbers read in the other frame (GL_POSITION set on the other side of gluLookAt),
    or None where a direction leaves the hemisphere its chart covers (`UnitVector`)."""
    k = scene.light_position(index)
    light = scene.lights[k]
    other = FRAMES[1 - FRAMES.index(light.frame)]
    flipped = dataclasses.replace(
        scene, lights=(*scene.lights[:k], dataclasses.replace(light, frame=other), *scene.lights[k + 1 :])
    )
    same = flipped.with_light_frame(index, light.frame).lights[k]
    at = f"lights.{index}"
    values = {f"{at}.position": np.asarray(same.position, np.float64)}  # xyz, in the light's own w
    turned = [(values[f"{at}.position"], light.position)] if light.directional else []
    if light.spot:
        values[f"{at}.spot_direction"] = np.asarray(same.spot_direction, np.float64)
        turned.append((values[f"{at}.spot_direction"], light.spot_direction))
    if any(np.dot(a, UnitVector.about(b).basis[0]) <= 0.2 * np.linalg.norm(a) for a, b in turned):
        return None
    return values


def _canonical(p: Parameter) -> Parameter:
    """The parameter with its scale taken to a power of two, so that scenes whose values differ
    only a little share one compiled program: fit's attenuation scales are the light's distance
    d to the powers 0, −1, −2, here 2^⌈log₂ d⌉ to them, as for positions."""
    t = p.transform
    if isinstance(t, NonNegative) and p.target.key in keys.ATTENUATIONS:
        power = keys.ATTENUATIONS.index(p.target.key)
        if power:
            bucket = 2.0 ** np.ceil(np.log2(t.scale ** (-1.0 / power)) - 1e-9)
            return dataclasses.replace(p, transform=NonNegative(float(bucket**-power), t.shape))
    return p


class _Candidates(eqx.Module):
    """Every group's solve as vmapped problems: group g moves the unknowns z = z_g + S_g·δ,
    S_g selecting its coordinates of the union of all groups' unknowns. `batches` holds
    (z_g, S_g, uses_g) stacked for groups of up to `SMALL` unknowns and for the rest, each
    padded with zero columns to its batch's largest size (the damping leaves their δ at 0): one
    vmap over all groups would pay the largest group's Jacobian columns for each. Paths outside the group (`uses`
    false) keep the scene's `values` exactly: a decoded start would not (a colour of 0 decodes
    to 5e-3). The residuals are the RGB differences at the covered `pixels`, times `weights`
    (0 leaves a residual out). `floor` is the mean variance 8-bit rounding adds to the compared
    residuals (q²/12, q = 1/255, for a linear target; in sRGB it follows the curve's slope). On an
    8-bit target, `regions` labels each residual's connected region of equal 8-bit value and
    `steps` is its rounding step in the compared units (0 on a float target), as the fit's
    covariance takes them."""

    model: ImageModel
    target: Float[Array, "P 3"]
    pixels: Int[Array, " P"]
    weights: Float[Array, "P 3"]
    floor: Float[Array, ""]
    regions: Int[Array, " R"]
    steps: Float[Array, " R"]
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

    def variances(self, z0, selection, delta, cost, J):
        """The variance of each decoded value component (all paths, in order, flattened) at δ:
        diag(D·Σ·Dᵀ), Σ = s²·(JᵀJ)⁻¹ + (1/12)·Σ_regions (J⁺q_region)(J⁺q_region)ᵀ, J = ∂r/∂δ
        (the solver's last), D = ∂values/∂δ, s² = max(2·cost/n, floor) as `explain`'s BIC takes
        it; the second term is the fit's model of 8-bit rounding, whose errors move together
        over a region of equal value (see `covariance`). Each unknown is first scaled to move
        its values by one unit (D's column norms), and JᵀJ's eigenvalues are floored there at
        1e-6 of the largest: a
        value the image hardly sees (a shininess whose lobe is gone, a colour near 0, where its
        transform flattens) has a large variance, as it should, not one shrunk by the flat
        transform or infinite."""
        decode = flatten(self.model.parameters)[1]
        D = jax.jacfwd(lambda d: jnp.concatenate([jnp.ravel(v) for v in decode(z0 + selection @ d).values()]))(delta)
        unit = 1 / jnp.maximum(jnp.linalg.norm(D, axis=0), 1e-30)
        J, D = J * unit, D * unit
        w, V = jnp.linalg.eigh(J.T @ J)
        inverse = (V / jnp.maximum(w, 1e-6 * jnp.max(w) + 1e-30)) @ V.T
        n = jnp.maximum(jnp.sum(self.weights), 1.0)
        s2 = jnp.maximum(2 * cost / n, self.floor)
        moved = jax.ops.segment_sum((J @ inverse) * self.steps[:, None], self.regions, len(self.regions))
        return jnp.sum((D @ (s2 * inverse + moved.T @ moved / 12)) * D, axis=1)


def levenberg_marquardt(residuals, delta0: Float[Array, " K"], steps: int):
    """`steps` Levenberg–Marquardt iterations on ½|r(δ)|² from δ0, with Marquardt's scaling:
    δ ← δ − (JᵀJ + λ·diag(JᵀJ))⁻¹Jᵀr, accepted when the cost falls (λ ÷ 3), else λ × 4. A
    column of J that is zero (a padded unknown) has a zero gradient and a floored diagonal, so
    its δ stays 0. A fixed count, not optimistix's while loop: under vmap every group runs the
    same steps anyway, and a scan of plain linearisations compiles and runs several times faster
    than the general solver (one linearisation and one residual per step). Returns δ, the cost,
    the cost after each step, and the last step's Jacobian ∂r/∂δ (at the δ it started from)."""

    def cost(delta):
        r = residuals(delta)
        return 0.5 * jnp.sum(r * r)

    def step(state, _):
        delta, damping, current, _ = state
        r, jvp = jax.linearize(residuals, delta)
        J = jax.vmap(jvp, out_axes=1)(jnp.eye(delta.size, dtype=delta.dtype))
        H, g = J.T @ J, J.T @ r
        scale = jnp.maximum(jnp.diag(H), 1e-9 * jnp.max(jnp.diag(H)) + 1e-30)
        trial = delta - jnp.linalg.solve(H + damping * jnp.diag(scale), g)
        new = cost(trial)
        better = new < current
        state = (
            jnp.where(better, trial, delta),
            jnp.where(better, damping / 3, damping * 4),
            jnp.where(better, new, current),
            J,
        )
        return state, state[2]

    r0 = residuals(delta0)
    start = (
        delta0,
        jnp.asarray(1e-3, delta0.dtype),
        0.5 * jnp.sum(r0 * r0),
        jnp.zeros((r0.size, delta0.size), r0.dtype),
    )
    (delta, _, final, J), history = jax.lax.scan(step, start, None, length=steps)
    return delta, final, history, J


def _compiled(candidates: _Candidates, steps: int):
    """The program solving all groups, compiled once per structure (scene layout, groups,
    shapes): scenes that differ only in values re-use it. Returns each group's unknowns, cost,
    whether it converged (cost still falling by under 1e-5 relative over the last 4 steps),
    each value component's variance (`_Candidates.variances`), and the cost at the scene's
    values."""
    dynamic, key = structure(candidates)
    static = key[0]

    def build():
        def solve_all(dynamic):
            c = eqx.combine(dynamic, static)

            def solve(z0, selection, uses):
                residuals = lambda delta: c.residuals(z0, selection, uses, delta)
                delta0 = jnp.zeros(selection.shape[1], z0.dtype)
                delta, cost, history, J = levenberg_marquardt(residuals, delta0, steps)
                converged = history[-5] - history[-1] <= 1e-5 * history[-1] + 1e-12
                return z0 + selection @ delta, cost, converged, c.variances(z0, selection, delta, cost, J)

            z0, selection, uses = c.batches[0][0][0], c.batches[0][1][0], c.batches[0][2][0]
            r0 = c.residuals(z0, selection, jnp.zeros_like(uses), jnp.zeros_like(selection[0]))
            solved = [jax.vmap(solve)(*batch) for batch in c.batches]
            return (*(jnp.concatenate(parts) for parts in zip(*solved)), 0.5 * jnp.sum(r0 * r0))

        return jax.jit(solve_all).lower(dynamic).compile()

    return PROGRAMS.get(("explain", key, steps), build), dynamic


def explain(
    scene: Scene | str | pathlib.Path,
    target,
    *,
    groups: Sequence[str] | None = None,
    mask=None,
    steps: int = 20,
    encoding: str = "linear",
) -> list[Explanation]:
    """Which one group of values, changed alone, explains how `target` differs from `scene`'s
    render: every candidate group (`candidate_groups`, or the names in `groups`) is fitted alone
    from the scene's values by Levenberg–Marquardt, all at once, and the results are returned
    best first by the Bayesian information criterion

        BIC = n·log(σ̂²) + k·log n,   σ̂² = max(2·cost/n, q̄²/12),

    n residuals, k unknowns: a group must remove more than log n per unknown from n·log σ̂² to
    beat a smaller one. σ̂² is floored at the variance 8-bit rounding adds, so that two groups
    that both explain a noise-free target exactly are told apart by their size, not by float
    rounding: q̄²/12 is the mean over the residuals of (q·d(decoded)/d(encoded))²/12, q = 1/255,
    which is q²/12 for a linear target and follows the sRGB curve's slope for an sRGB one. A
    frame group has no unknowns: it is the light's numbers read in the other frame.

    An explanation is `good` when it removes at least 98% of the initial cost (a group leaving
    more unexplained is at best part of the answer: another change, or several, is at work; a
    shininess and a specular colour changed together left 3% and 29% to the best group alone in
    the two cases measured, one group's own change under 1% after the fixed number of steps) and
    its evidence over no change, BIC₀ − BIC, is at least 10 (Kass and Raftery's "very strong";
    on pure noise a k-unknown group removes only about k/n of the cost, so its evidence is about
    −k·log n). When the first is not good, no group alone explains the difference, and pairs
    are tried next: each of the `PAIRED` groups that removed the most cost alone with every other
    group (when two values changed, one of them mostly explains a good part alone), fitted
    together in a second compiled program (one per structure, as the first) and ranked with the
    single groups by the same BIC. When no pair is good either, nothing found explains it. Pairs
    are tried too after a good first group that leaves σ̂² over `LEFT_OVER` times the rounding's
    variance: after a large move of two values, one of them alone (a light run off towards a
    direction) can remove 98% and more, where the right group leaves only the rounding (1-2
    times its variance). The BIC then ranks the pairs with the single groups: a pair comes first
    only where it removes more than log n per extra unknown from n·log σ̂² (on a noisy target,
    where every group leaves the noise and so pairs are always tried, seldom).

    A fitted value's standard error is the linearised one, √diag(D·Σ·Dᵀ) with J the residuals'
    and D the values' derivatives by the group's unknowns, and Σ = σ̂²·(JᵀJ)⁻¹ (σ̂² as above) plus,
    on an 8-bit target, the fit's term for its rounding, whose errors move together over each
    region of equal value (see `_Candidates.variances`): the same error `fit` gives those values.

    **Arguments:**

    - `scene`: a `Scene` or a scene file.
    - `target`: an image file or an (H, W, 3|4) array.
    - `groups`: the names of the candidate groups to try (default: all of `candidate_groups`).
    - `mask`: an (H, W) boolean array picking the pixels to compare (default: those an object
        covers).
    - `steps`: the Levenberg–Marquardt steps each group takes.
    - `encoding`: how the target holds its colours, "linear" or "srgb" (see `FitOptions`).

    **Returns:**

    One `Explanation` per group (and per pair, when pairs were tried), best first.
    """
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    held, eight_bit = read_target(target, scene, encoding)
    image = _Target(held[..., :3], encoding, eight_bit)
    available = candidate_groups(scene)
    if groups is not None:
        names = [g.name for g in available]
        for name in groups:
            if name not in names:
                raise ArgumentError(
                    "groups", name, f"is not a candidate group of this scene; they are: {', '.join(names)}"
                )
        available = [g for g in available if g.name in groups]
    if not available:
        raise ArgumentError("groups", "", "name at least one group")

    singles, floor = _solved(scene, _Layout.of(scene, available, available), image, mask, steps)
    best = singles[0]
    if len(available) < 2 or (best.good and 2 * best.cost / max(best.residuals, 1) <= LEFT_OVER * floor):
        return singles
    ranked = sorted(singles, key=lambda e: -e.cost_reduction)
    paired = _pairs([next(g for g in available if g.name == e.group) for e in ranked], PAIRED, available)
    pairs = _solved(scene, _Layout.of(scene, paired, available), image, mask, steps)[0] if paired else []
    return sorted([*singles, *pairs], key=lambda e: e.bic)


class _Target(NamedTuple):
    """The target's (H, W, 3) values as its file or array holds them, how they are encoded,
    and whether they are 8-bit."""

    held: np.ndarray
    encoding: str
    eight_bit: bool


def _solved(scene: Scene, layout: "_Layout", image: _Target, mask, steps: int) -> tuple[list[Explanation], float]:
    """The layout's groups solved in one compiled program, as `Explanation`s, best first, and
    the rounding variance that floors σ̂²."""
    candidates = _candidates(scene, layout, image, mask)
    compiled, dynamic = _compiled(candidates, steps)
    zs, costs, converged, variances, start_cost = jax.block_until_ready(compiled(dynamic))
    m = int(np.sum(np.asarray(candidates.weights)))
    solved = (np.asarray(zs), np.asarray(costs, np.float64), np.asarray(converged), np.asarray(variances, np.float64))
    floor = float(candidates.floor)
    return _explanations(scene, layout, *solved, float(start_cost), m, floor), floor


@dataclasses.dataclass(frozen=True)
class _Layout:
    """The union of the unknowns of all candidate groups: its parameters, each path's offset into
    z and into the flattened values, the scene's values, the frame groups' starts (by light), and
    the groups solved (small ones first) with their sizes. Pairs take the union of all the
    candidates, not of their own groups, so that every choice of pairs has one structure."""

    groups: list[_Group]
    sizes: list[int]
    parameters: tuple[Parameter, ...]
    offsets: dict[str, int]
    components: dict[str, int]
    before: dict[str, np.ndarray]
    frames: dict[int, dict[str, np.ndarray]]

    @classmethod
    def of(cls, scene: Scene, groups: list[_Group], candidates: list[_Group]) -> "_Layout":
        frames = {i: _frame_start(scene, i) for g in candidates for i in g.frames}
        union = [*(p for g in candidates for p in g.paths), *(p for v in frames.values() for p in v)]
        union = list(dict.fromkeys(union))
        parameters = tuple(_canonical(resolve(scene, path)) for path in union)
        before = {p.path: _unit(p, np.asarray(p.get(scene.lighting), np.float64)) for p in parameters}
        offsets = dict(zip(union, np.cumsum([0] + [p.transform.size for p in parameters]).tolist()))
        components = dict(zip(union, np.cumsum([0] + [np.size(before[path]) for path in union]).tolist()))
        size = {p.path: p.transform.size for p in parameters}
        sizes = [sum(size[path] for path in g.paths) for g in groups]
        order = sorted(range(len(groups)), key=lambda i: (sizes[i] > SMALL, i))
        groups, sizes = [groups[i] for i in order], [sizes[i] for i in order]
        return cls(groups, sizes, parameters, offsets, components, before, frames)

    def parameter(self, path: str) -> Parameter:
        return self.parameters[list(self.offsets).index(path)]

    def decoded(self, path: str, z) -> np.ndarray:
        p, start = self.parameter(path), self.offsets[path]
        return np.asarray(p.transform.decode(jnp.asarray(z[start : start + p.transform.size])), np.float64)

    def stderr(self, path: str, variances) -> np.ndarray:
        start, shape = self.components[path], np.shape(self.before[path])
        return np.sqrt(np.maximum(variances[start : start + int(np.prod(shape))], 0.0)).reshape(shape)

    def bounds(self, path: str) -> tuple[float, float] | None:
        """The value's (low, high) bounds in GL, or None (positions, directions)."""
        return self.parameter(path).transform.bounds


def _candidates(scene: Scene, layout: _Layout, image: _Target, mask) -> _Candidates:
    """Every group's problem, in batches of small and large groups (see `_Candidates`)."""
    model = ImageModel(prepare(scene), to_jax(scene.lighting), layout.parameters)
    covered = model.renderer.covered().reshape(-1)
    pixels = np.flatnonzero(covered)
    keep = covered if mask is None else covered & np.asarray(mask, bool).reshape(-1)
    weights = np.repeat(keep[pixels, None], 3, axis=1).astype(np.float64)
    held = image.held.reshape(-1, 3)[pixels]
    regions, steps = _rounding(model.renderer.shape, pixels, keep[pixels], held, image)
    encode, _, n = flatten(layout.parameters)
    z0 = encode(layout.before)
    dtype = jnp.result_type(float)
    sizes, batches = layout.sizes, []
    for members in ([i for i, k in enumerate(sizes) if k <= SMALL], [i for i, k in enumerate(sizes) if k > SMALL]):
        if members:
            batches.append(
                _batch(
                    layout, [layout.groups[i] for i in members], z0, n, max(max(sizes[i] for i in members), 1), dtype
                )
            )
    return _Candidates(
        model,
        jnp.asarray(decoded(held, image.encoding), dtype),
        jnp.asarray(pixels, jnp.int32),
        jnp.asarray(weights, dtype),
        jnp.asarray(np.sum(weights * rounding_variance(held, image.encoding)) / max(np.sum(weights), 1.0), dtype),
        jnp.asarray(regions, jnp.int32),
        jnp.asarray(steps, dtype),
        tuple(jnp.asarray(layout.before[p.path], dtype) for p in layout.parameters),
        tuple(batches),
    )


def _rounding(shape, pixels: np.ndarray, kept: np.ndarray, held: np.ndarray, image: _Target):
    """Each residual's (pixel, channel) label of its region of equal 8-bit value among the kept
    pixels, numbered from 0, and its rounding step in the compared units (0 where the pixel is
    not kept or the target is not 8-bit)."""
    regions = np.zeros((len(pixels), 3), np.int64)
    regions[kept] = equal_value_regions(shape, pixels[kept], held[kept]).reshape(-1, 3)
    steps = QUANTUM * decoded_slope(held, image.encoding) * kept[:, None] * image.eight_bit
    return np.unique(regions, return_inverse=True)[1].ravel(), steps.ravel()


def _batch(layout: _Layout, groups: list[_Group], z0: np.ndarray, n: int, width: int, dtype):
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


def _explanations(
    scene: Scene, layout: _Layout, zs, costs, converged, variances, start_cost: float, m: int, floor: float
) -> list[Explanation]:
    """Each group's `Explanation` from its solve, best first by BIC (see `explain`)."""
    information = lambda cost, k: m * np.log(max(2 * cost / max(m, 1), floor)) + k * np.log(max(m, 1))  # noqa: E731
    bic0 = information(start_cost, 0)
    explanations = []
    for g, z, cost, ok, variance, k in zip(layout.groups, zs, costs, converged, variances, layout.sizes):
        values, was = {}, {}
        for i in g.frames:
            frame = scene.light(i).frame
            values[f"lights.{i}.frame"], was[f"lights.{i}.frame"] = FRAMES[1 - FRAMES.index(frame)], frame
        # only the group's own values: decoding all of them for every group was a fifth of a call
        values |= {p: layout.decoded(p, z) for p in g.paths}
        was |= {p: layout.before[p] for p in g.paths}
        stderr = {p: layout.stderr(p, variance) for p in g.paths}
        reduction = float(np.clip(1 - cost / start_cost, 0.0, 1.0)) if start_cost > 0 else 0.0
        bic = information(float(cost), k)
        explanations.append(
            Explanation(
                group=g.name,
                groups=g.parts or (g.name,),
                values=values,
                before=was,
                stderr=stderr,
                cost_reduction=reduction,
                cost=float(cost),
                start_cost=start_cost,
                residuals=m,
                unknowns=k,
                bic=bic,
                evidence=bic0 - bic,
                good=bool(reduction >= GOOD_REDUCTION and bic0 - bic >= GOOD_EVIDENCE),
                converged=bool(ok),
                gl=tuple(
                    gl_calls(
                        scene, values | {p: _written(values[p], stderr[p], layout.bounds(p)) for p in g.paths}, was
                    )
                ),
            )
        )
    return sorted(explanations, key=lambda e: e.bic)


def _unit(p: Parameter, value: np.ndarray) -> np.ndarray:
    """Directions (spot directions, directional lights' positions) as the unit vectors a fit sees."""
    return value / np.linalg.norm(value) if isinstance(p.transform, UnitVector) else value


def _moved(value: np.ndarray, was: np.ndarray) -> bool:
    """Whether a fitted value differs from the scene's by more than 2% of its size (or of 0.25,
    an eighth-bit-step-scale floor for colours near zero): smaller moves are the fit's noise."""
    return float(np.max(np.abs(value - was))) > 0.02 * max(float(np.max(np.abs(was))), 0.25)


def _written(value, stderr, bounds: tuple[float, float] | None) -> np.ndarray:
    """The value as a person writes it: the bound where it lies within `NEAR_BOUND` standard
    errors of one, else rounded to its standard error's leading digit (never past its own)."""
    v, s = np.asarray(value, np.float64), np.asarray(stderr, np.float64)
    known = np.isfinite(s) & (s > 0)
    digits = -np.floor(np.log10(np.where(known, s, 1.0)))
    digits = np.where(v != 0, np.maximum(digits, -np.floor(np.log10(np.abs(np.where(v != 0, v, 1.0))))), digits)
    out = np.where(known, [np.round(x, int(d)) for x, d in zip(v.ravel(), digits.ravel())], v.ravel()).reshape(v.shape)
    if bounds is None:
        return out
    nearer = np.where(v - bounds[0] <= bounds[1] - v, bounds[0], bounds[1])
    return np.where(np.abs(v - nearer) <= NEAR_BOUND * np.where(np.isnan(s), 0.0, s), nearer, out)


def _numbers(values) -> str:
    values = np.atleast_1d(np.asarray(values, np.float64))
    text = ", ".join(f"{v:.4g}" for v in values)
    return text if values.size == 1 else "{" + text + "}"


def gl_calls(scene: Scene, values: dict, before: dict) -> list[str]:
    """The GL calls that make the change to `values`, each with the scene's value as a comment;
    values that did not move are left out."""
    calls = []
    for path, value in values.items():
        target, was = parse(scene, path), before[path]
        if target.is_frame:
            calls.append(_frame_call(target.index, value, was))
        elif _moved(value, was):
            calls.append(_value_call(scene, target, value, was))
    return calls


def _frame_call(index: int, frame: str, was: str) -> str:
    where = (
        "in display(), after gluLookAt (world frame: fixed in the scene)"
        if frame == "world"
        else "under an identity modelview, as in init() (eye frame: moves with the viewer)"
    )
    return f"glLightfv(GL_LIGHT{index}, GL_POSITION, ...);  // set {where}; was the {was} frame"


def _value_call(scene: Scene, target, value, was) -> str:
    if target.kind == "light_model":
        alpha = scene.light_model.ambient[3]
        return f"glLightModelfv(GL_LIGHT_MODEL_AMBIENT, {_numbers([*value, alpha])});  // was {_numbers([*was, alpha])}"
    if target.kind == "light":
        light, key = scene.light(target.index), target.key
        tail = (
            [light.w]
            if key == "position"
            else []
            if key == "spot_direction" or np.ndim(value) == 0
            else [getattr(light, key)[3]]
        )
        suffix = "fv" if np.ndim(value) else "f"
        return (
            f"glLight{suffix}(GL_LIGHT{light.index}, {keys.GL_LIGHT[key]}, {_numbers([*np.atleast_1d(value), *tail])});"
            f"  // was {_numbers([*np.atleast_1d(was), *tail])}"
        )
    obj, side, key = scene.objects[target.index], keys.GL_SIDE[target.side], target.key
    if key == "shininess":
        return f"glMaterialf({side}, GL_SHININESS, {float(value):.4g});  // was {float(was):.4g}"
    material = getattr(obj, target.side)
    alpha = getattr(material, "diffuse" if key == "ambient_and_diffuse" else key)[3]
    return (
        f"glMaterialfv({side}, {keys.GL_MATERIAL[key]}, {_numbers([*value, alpha])});  // was {_numbers([*was, alpha])}"
    )


def format_explanations(explanations: Sequence[Explanation], runners_up: int = 3) -> str:
    """The answer in GL calls (or that there is none), then the runner-up groups and how far
    behind they are in BIC."""
    if not explanations:
        return "no candidate groups"
    best = explanations[0]
    lines = []
    if best.good:
        lines.append(
            f"explained by {best.group}: removes {100 * best.cost_reduction:.1f}% of the difference "
            f"(cost {best.start_cost:.4g} -> {best.cost:.4g} over {best.residuals} residuals; "
            f"evidence over no change ΔBIC = {best.evidence:.1f})"
        )
        lines += [f"    {call}" for call in best.gl] or ["    (no value moved by more than its noise)"]
    else:
        lines.append(
            f"no single group or pair of groups explains the difference: the best, {best.group}, removes "
            f"{100 * best.cost_reduction:.1f}% of it (cost {best.start_cost:.4g} -> {best.cost:.4g}; "
            f"ΔBIC over no change {best.evidence:.1f}); a good explanation removes ≥ {100 * GOOD_REDUCTION:.0f}% "
            f"with ΔBIC ≥ {GOOD_EVIDENCE:g}"
        )
    equal = [e for e in explanations[1:] if best.good and e.good and e.cost_reduction >= best.cost_reduction - 0.005]
    for e in equal:
        lines.append(
            f"as exactly, with {e.unknowns} unknowns to {best.unknowns} (BIC +{e.bic - best.bic:.1f}): {e.group}"
        )
        lines += [f"    {call}" for call in e.gl]
    rest = [e for e in explanations[1:] if e not in equal][:runners_up]
    if rest:
        lines.append("runners-up (BIC behind the best; cost removed):")
        lines += [f"    {e.group:<36} +{e.bic - best.bic:10.1f}   {100 * e.cost_reduction:5.1f}%" for e in rest]
    return "\n".join(lines)
