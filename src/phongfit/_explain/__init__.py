"""Explaining a difference: which one group of lighting values, changed alone, turns a scene's
render into a target image — every candidate group fitted at once in one compiled program, and
ranked by the Bayesian information criterion so that a bigger group does not win by its freedom;
when no group alone explains it, pairs of the groups that explained most, in a second program."""

import dataclasses
import pathlib
from collections.abc import Sequence

import numpy as np

from .._errors import ArgumentError
from .._fit import FRAMES
from .._plain import fields
from .._scene import Scene, load_scene
from .._target import read_target
from ._calls import gl_calls as gl_calls, gl_numbers as gl_numbers, written
from ._candidates import Solutions, Target, solved
from ._groups import Layout, candidate_groups as candidate_groups, pairs

GOOD_REDUCTION = 0.98
GOOD_EVIDENCE = 10.0
PAIRED = 3  # pairs tried: each of the groups that removed the most cost alone, this many, with every other
LEFT_OVER = 4.0  # pairs are tried after a good single group that leaves σ̂² over this many times the rounding's


@dataclasses.dataclass(frozen=True)
class Explanation:
    """One candidate group (or a pair of them, `groups`) fitted alone from the scene's values.

    `values` and `before` map the group's paths to the fitted and the scene's values (a frame
    as "eye" or "world"), `stderr` to the fitted values' standard errors (see `explain`; none for
    a frame); `cost` and `start_cost` are ½Σr² over the fitted residuals
    (`residuals` of them) after and before; `cost_reduction` = 1 − cost/start_cost, clipped to
    [0, 1]. `bic` = n·log(2·cost/n) + k·log n for k unknowns; `evidence` = BIC(no change) − bic,
    how strongly the change beats leaving the scene as it is. `good`: the group explains the
    difference (see `explain`). `converged`: the fit's stationary test (or its tolerances) holds
    after the last step. `gl`: the change as GL calls, one per value that moved, each
    value written as a person would: at a bound when it lies within 2 standard errors of it, else
    as the scene's when it lies as near that (and then left out when the whole value is), else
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
    from the scene's values by the fit's Levenberg–Marquardt, all at once, and the results are returned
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
    and D the values' derivatives by the group's unknowns, and Σ = σ̂²·(JᵀJ)⁻¹ (σ̂² as above), on
    an 8-bit target split as the fit splits it: the noise beyond the rounding, σ̂² − q²/12, and
    the rounding's own term, its errors alike where the values are alike (the fit's covariance,
    `_least_squares.covariance`): the same error `fit` gives those values.

    **Arguments:**

    - `scene`: a `Scene` or a scene file.
    - `target`: an image file or an (H, W, 3|4) array.
    - `groups`: the names of the candidate groups to try (default: all of `candidate_groups`).
    - `mask`: an (H, W) boolean array picking the pixels to compare (default: those an object
        covers).
    - `steps`: the Levenberg–Marquardt steps each group takes (its fixed step budget).
    - `encoding`: how the target holds its colours, "linear" or "srgb" (see `FitOptions`).

    **Returns:**

    One `Explanation` per group (and per pair, when pairs were tried), best first.
    """
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    held, eight_bit = read_target(target, scene, encoding)
    image = Target(held[..., :3], encoding, eight_bit)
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

    singles, floor = _ranked(scene, Layout.of(scene, available, available), image, mask, steps)
    best = singles[0]
    if len(available) < 2 or (best.good and 2 * best.cost / max(best.residuals, 1) <= LEFT_OVER * floor):
        return singles
    ranked = sorted(singles, key=lambda e: -e.cost_reduction)
    paired = pairs([next(g for g in available if g.name == e.group) for e in ranked], PAIRED, available)
    tried = _ranked(scene, Layout.of(scene, paired, available), image, mask, steps)[0] if paired else []
    return sorted([*singles, *tried], key=lambda e: e.bic)


def _ranked(scene: Scene, layout: Layout, image: Target, mask, steps: int) -> tuple[list[Explanation], float]:
    """The layout's groups solved (`solved`), as `Explanation`s best first, and the rounding
    variance that floors σ̂²."""
    solutions = solved(scene, layout, image, mask, steps)
    return _explanations(scene, layout, solutions), solutions.floor


def _explanations(scene: Scene, layout: Layout, solutions: Solutions) -> list[Explanation]:
    """Each group's `Explanation` from its solve, best first by BIC (see `explain`)."""
    zs, costs, converged, variances, start_cost, m, floor = solutions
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
                        scene,
                        values | {p: written(values[p], stderr[p], layout.bounds(p), was[p]) for p in g.paths},
                        was,
                    )
                ),
            )
        )
    return sorted(explanations, key=lambda e: e.bic)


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
