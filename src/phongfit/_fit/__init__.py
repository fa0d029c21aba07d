"""Fitting: free lighting values recovered from target images by second-order least squares
(optimistix), with multi-start over light positions, values on GL's bounds held there,
standard errors from the Gauss–Newton covariance (cluster-robust where the residuals are
correlated) and a plain-words account of what the images cannot determine.

`fit` and `fit_many` check their arguments, make each fit's `Setup` and run the batch, one fit
or many, through one pipeline of stages (`_pipeline`)."""

from collections.abc import Sequence

from .._errors import ArgumentError
from .._params import parametrize
from .._scene import Scene, load_scene
from .._target import ENCODINGS as ENCODINGS, QUANTUM as QUANTUM, load_target as load_target
from ._choices import FRAMES as FRAMES, fit_choice, is_choice, with_choices as with_choices
from ._fits import many_fits, one_fit
from ._options import LOSSES as LOSSES, FitOptions as FitOptions, Solver, solver_of as solver_of
from ._outliers import check
from ._pipeline import run
from ._problem import Setup, make_setup as make_setup
from ._result import FitResult as FitResult
from ._search import TRUST_REGION, coarse as coarse, searched_paths
from ._solve import best_index as best_index, compiled_solver as compiled_solver, live_steps as live_steps
from ._solvers import SOLVERS as SOLVERS, STATIONARY as STATIONARY, solver_name, stationary as stationary


def _listed(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _scenes(scenes) -> list[Scene]:
    return [s if isinstance(s, Scene) else load_scene(s) for s in scenes]


def _check_free(free: Sequence[str]) -> None:
    if isinstance(free, str):
        raise ArgumentError("free", free, 'must be a list of paths, e.g. ["lights.0.position"]')
    if not free:
        raise ArgumentError("free", "", "name at least one parameter to fit")


def fit(
    scene: "Scene | str | Sequence",
    target,
    free: Sequence[str],
    solver: "str | Solver" = "lm",
    options: FitOptions | None = None,
    *,
    mask=None,
    devices=None,
    **keywords,
) -> FitResult:
    """Fit the `free` paths of `scene` so that its render matches `target`.

    **Arguments:**

    - `scene`: a `Scene`, a scene file, or a list of them (views or lighting conditions that
        share the free values).
    - `target`: an image file (EXR/TIFF/HDR float, PNG 8-bit) or an (H, W, 3|4) array (floats,
        or uint8 and uint16 read as k/255 and k/65535, as their PNGs would be); a list, one per
        scene.
    - `free`: the dotted paths of the values to fit, e.g. `["lights.0.position"]`.
    - `solver`: "lm" (Levenberg–Marquardt), "dogleg", "gauss-newton" or "bfgs", or an optimistix
        least-squares solver or minimiser, used as given.
    - `options`: a `FitOptions`; its fields may also be given as keywords.
    - `mask`: one boolean (H, W) per view picking the pixels to fit (default: those an object
        covers).
    - `devices`: a list of JAX devices, or "all", to split the fitted pixels among: for images
        too large for one device. The result is the same as on one device, to rounding.

    **Returns:**

    A `FitResult`: the fitted values and scene, standard errors, the solver's outcome, and what
    the images do not determine.
    """
    options = FitOptions.of(options, keywords)
    _check_free(free)
    optimiser = solver_of(solver, options)
    scenes, targets = _listed(scene), _listed(target)
    masks = _listed(mask) if isinstance(mask, (list, tuple)) else [mask] * len(scenes)
    if len(scenes) != len(targets):
        raise ArgumentError("target", "", f"{len(targets)} targets for {len(scenes)} scenes; give one per scene")
    scenes = _scenes(scenes)
    choices = [p for p in free if is_choice(scenes[0], p)]
    if choices:
        if len(choices) > 1:
            raise ArgumentError("free", choices[1], "one frame at a time")
        return fit_choice(
            fit, choices[0], scenes, targets, free, solver=solver, options=options, mask=masks, devices=devices
        )

    setup = make_setup(scenes, targets, masks, free, options)
    searched = searched_paths(setup.problem)
    name = solver_name(optimiser)
    if searched and name not in TRUST_REGION.values():
        raise ArgumentError(
            "solver",
            solver if isinstance(solver, str) else name,
            f"{searched[0]} is fitted by a search that alternates with a trust-region "
            f"solve ({' or '.join(TRUST_REGION)}): an undamped step jumps across the spot's cone edge",
        )
    solve = lambda setup, options: run(one_fit(setup, options, devices, bool(searched)), optimiser, options)[0]
    return check(solve(setup, options), setup, options, solve)


def fit_many(
    scenes: "Scene | str | Sequence",
    targets: Sequence,
    free: Sequence[str],
    solver: "str | Solver" = "lm",
    options: FitOptions | None = None,
    *,
    masks=None,
    devices=None,
    **keywords,
) -> list[FitResult]:
    """Independent fits of the same `free` paths, one per target, solved together: each step of
    a fit (the exploration of its starts, its solve, the values held at a bound) is one compiled
    program for the whole batch (vmap over the fits, and over each fit's starts).

    **Arguments:**

    - `scenes`: one scene for every target, or one scene per target, all of the same structure
        (the same objects, lights and image size; values and geometry may differ).
    - `targets`: the target images, as `fit` takes them.
    - `free`, `solver`, `options` (and its fields as keywords): as for `fit`; `verbose` and
        `history` are not kept for a batch.
    - `masks`: one mask for every target, or one per target.
    - `devices`: a list of JAX devices, or "all", to split the fits among.

    **Returns:**

    One `FitResult` per target: what `fit` gives for that scene and target alone.
    """
    options = FitOptions.of(options, keywords)
    _check_free(free)
    optimiser = solver_of(solver, options)
    setups = _batch_setups(scenes, list(targets), masks, free, options)
    searched = searched_paths(setups[0].problem) if setups else []
    if searched:
        raise ArgumentError("free", searched[0], "is fitted by a search that fit_many does not batch; use fit")
    solve = lambda setup, options: run(many_fits([setup], devices), optimiser, options)[0]
    results = run(many_fits(setups, devices), optimiser, options)
    return [check(result, setup, options, solve) for result, setup in zip(results, setups)]


def _batch_setups(scenes, targets: list, masks, free: Sequence[str], options: FitOptions) -> list[Setup]:
    """`fit_many`'s setups: one scene (or one per target) and one mask (or one per target), each
    distinct scene's visibility traced once."""
    scenes = list(scenes) if isinstance(scenes, (list, tuple)) else [scenes] * len(targets)
    masks = list(masks) if isinstance(masks, (list, tuple)) else [masks] * len(targets)
    if len(scenes) != len(targets) or len(masks) != len(targets):
        raise ArgumentError(
            "targets",
            "",
            f"{len(targets)} targets for {len(scenes)} scenes and {len(masks)} masks; "
            "give one scene (or one per target) and one mask (or one per target)",
        )
    loaded = {id(s): s if isinstance(s, Scene) else load_scene(s) for s in scenes}
    for path in free:
        if loaded and is_choice(next(iter(loaded.values())), path):
            raise ArgumentError("free", path, "fit_many fits continuous values; fit a light's frame with fit")
    models = {k: parametrize(s, free)[1].model for k, s in loaded.items()}  # one visibility per distinct scene
    return [
        make_setup([loaded[id(s)]], [t], [m], free, options, [models[id(s)]]) for s, t, m in zip(scenes, targets, masks)
    ]
