"""Fitting: free lighting values recovered from target images by second-order least squares
(optimistix), with multi-start over light positions, values on GL's bounds held there,
standard errors from the Gauss–Newton covariance (cluster-robust where the residuals are
correlated) and a plain-words account of what the images cannot determine."""

import dataclasses
import functools
import time
from collections.abc import Sequence

import jax
import numpy as np

from .._errors import ArgumentError
from .._params import parametrize
from .._scene import Scene, load_scene
from .._target import ENCODINGS as ENCODINGS, QUANTUM as QUANTUM, load_target as load_target
from ._bounds import ROUNDS, next_hold
from ._choices import FRAMES as FRAMES, fit_choice, is_choice, with_choices as with_choices
from ._devices import shard_pixels, sharding, stacked
from ._evaluation import evaluate, evaluate_batch, finish, own_rows, unpadded
from ._options import LOSSES as LOSSES, FitOptions as FitOptions, Solver, solver_of
from ._problem import make_setup
from ._result import FitResult as FitResult
from ._search import EXPLORE_STEPS, TRUST_REGION, Trials, coarse, search, searched_paths
from ._solve import best_index, compiled_solver, pick, recording
from ._solvers import SOLVERS as SOLVERS, solver_name
from ._uncertainty import covariance, identifiability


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
    return _solve(setup, optimiser, options, devices, name, bool(searched))


def _solve(setup, optimiser, options: FitOptions, devices, name: str, searched: bool) -> FitResult:
    """One fit: its starts explored on a coarse grid of the pixels and the best solved on all of
    them (or every start solved, between the searches of what the gradient does not see, when
    there are any), the values near a bound held there and solved again, and the result."""
    place = (lambda p: p) if devices is None else (lambda p: shard_pixels(p, devices))
    problem = place(setup.problem)
    z_starts, z0 = jax.device_put((setup.z_starts, setup.z_starts[0]))
    with recording(options.verbose) as (session, recorder):
        t0 = time.perf_counter()
        explore = len(z_starts) > 1 and not searched
        said = lambda what: what if options.verbose else None
        if explore:
            explorer, explored = compiled_solver(
                place(coarse([setup.problem])[0]),
                z_starts,
                optimiser,
                EXPLORE_STEPS,
                False,
                announce=said(f"the exploration of {len(z_starts)} starts"),
            )
        starts = jax.device_put(setup.z_starts[:1]) if explore else z_starts
        compiled, dynamic = compiled_solver(
            problem,
            starts,
            optimiser,
            options.max_steps,
            bool(options.verbose) or options.history,
            announce=said("the solve"),
        )
        compile_time = time.perf_counter() - t0
        t0 = time.perf_counter()

        def solve(dynamic_and_starts):  # the solutions read back to the host, which picks among them
            solved, at_best = compiled(dynamic_and_starts, session)
            return jax.device_get(solved), at_best

        if explore:
            zs, costs = jax.device_get(explorer(explored, session)[0][:2])
            dynamic = (dynamic[0], jax.device_put(zs[best_index(costs, np)][None]))
        (zs, costs, results, steps), at_best = solve(dynamic)
        intervals = {}
        if searched:
            trials = Trials()
            zs, costs, results, steps, intervals = search(
                setup.problem, solve, dynamic[0], (zs, costs, results, steps), trials
            )
            at_best = None  # the searches moved the solution
            name += (
                f" (the last of its solves, between searches of the values the gradient does not see: "
                f"{trials.count} trial points)"
            )
        elif devices is not None:  # the solve's residuals were padded for the devices
            rows = own_rows(setup.problem, problem)
            at_best = tuple(np.asarray(x)[rows] for x in at_best)
        best = int(best_index(costs, np))
        z, solved = zs[best], pick((costs, results, steps), best)
        evaluation = evaluate(setup.problem, z, z0, at_best)
        hold = np.zeros(len(z))
        for _ in range(ROUNDS):
            new_hold, z_next = next_hold(setup.problem.parameters, hold, *_host(setup, hold, z, evaluation))
            if np.array_equal(new_hold, hold) and np.array_equal(z_next, z):
                break
            hold = new_hold
            held = _holding(dynamic[0], hold)
            starts = jax.device_put(np.broadcast_to(np.asarray(z_next, z.dtype), (len(dynamic[1]), len(z))))
            (zs, costs, results, steps), _ = solve((held, starts))
            z, solved = zs[0], pick((costs, results, steps), 0)
            evaluation = evaluate(_holding(setup.problem, hold), z, z0, None)
        run_time = time.perf_counter() - t0
    cost, result, num_steps = solved
    return finish(
        setup,
        float(cost),
        result,
        int(num_steps),
        evaluation,
        intervals,
        name,
        compile_time,
        run_time,
        list(recorder.costs),
        hold,
    )


def _holding(problem, hold: np.ndarray):
    """`problem` with the unknowns `hold` marks held at their bounds, and not moving."""
    put = lambda x, like: jax.device_put(np.asarray(x, like.dtype), like.sharding)
    return dataclasses.replace(problem, hold=put(hold, problem.hold), moving=put(hold == 0, problem.moving))


def _host(setup, hold: np.ndarray, z, evaluation) -> tuple:
    """(z, r, J, D, the flat values, the unknowns' covariance) at a solution, in float64 on the host."""
    as64 = lambda x: np.asarray(x, dtype=np.float64)
    values = np.concatenate([np.ravel(as64(evaluation.values[p.path])) for p in setup.problem.parameters])
    r, J = as64(evaluation.residual), as64(evaluation.jacobian)
    cov = covariance(setup.problem, r, J, setup.rounding if setup.eight_bit else None, hold)[0]
    owners = [p for p in setup.problem.parameters for _ in range(p.transform.size)]
    cov[identifiability(J.T @ J, owners, setup.scenes[0])[0]] = np.inf  # an undetermined value is not held
    return as64(z), r, J, as64(evaluation.units), values, cov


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
    targets = list(targets)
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
    setups = [
        make_setup([loaded[id(s)]], [t], [m], free, options, [models[id(s)]]) for s, t, m in zip(scenes, targets, masks)
    ]
    searched = searched_paths(setups[0].problem) if setups else []
    if searched:
        raise ArgumentError("free", searched[0], "is fitted by a search that fit_many does not batch; use fit")
    problems, batch = stacked([s.problem for s in setups], devices)
    starts = np.stack([setups[min(k, len(setups) - 1)].z_starts for k in range(batch)])
    place = functools.partial(jax.device_put, device=None if devices is None else sharding(devices))
    z_starts, z0s = place((starts, starts[:, 0]))
    t0 = time.perf_counter()
    explore = z_starts.shape[1] > 1
    if explore:
        explorers = stacked(coarse([s.problem for s in setups]), devices)[0]
        explorer, explored = compiled_solver(explorers, z_starts, optimiser, EXPLORE_STEPS, False, batched=True)
    compiled, dynamic = compiled_solver(
        problems, place(starts[:, :1]), optimiser, options.max_steps, False, batched=True
    )
    compile_time = time.perf_counter() - t0
    t0 = time.perf_counter()
    if explore:
        zs, costs = jax.device_get(explorer(explored, np.int32(0))[0][:2])
        dynamic = (dynamic[0], place(zs[np.arange(batch), best_index(costs, np)][:, None]))
    solved, at_bests = compiled(dynamic, np.int32(0))
    zs, costs, results, steps = jax.device_get(solved)
    evaluations = jax.device_get(evaluate_batch(problems, zs[:, 0], z0s, at_bests))
    holds = np.zeros((batch, zs.shape[-1]))
    for _ in range(ROUNDS):
        moved = [
            next_hold(setup.problem.parameters, holds[k], *_host(setup, holds[k], zs[k, 0], own))
            for k, setup in enumerate(setups)
            for own in [unpadded(evaluations, k, setup.problem, problems)]
        ]
        if all(np.array_equal(h, holds[k]) and np.array_equal(z, zs[k, 0]) for k, (h, z) in enumerate(moved)):
            break
        holds[: len(setups)] = [h for h, _ in moved]
        z_next = np.array(zs[:, 0])
        z_next[: len(setups)] = [z for _, z in moved]
        held = _holding(dynamic[0], holds)
        solved, _ = compiled((held, place(np.asarray(z_next, zs.dtype)[:, None])), np.int32(0))
        zs, costs, results, steps = jax.device_get(solved)
        evaluations = jax.device_get(evaluate_batch(_holding(problems, holds), zs[:, 0], z0s, None))
    run_time = (time.perf_counter() - t0) / len(setups)
    return [
        finish(
            setup,
            float(costs[k, 0]),
            pick(results, (k, 0)),
            int(steps[k, 0]),
            unpadded(evaluations, k, setup.problem, problems),
            {},
            solver_name(optimiser),
            compile_time,
            run_time,
            [],
            holds[k],
        )
        for k, setup in enumerate(setups)
    ]
