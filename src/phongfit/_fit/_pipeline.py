"""A batch of fits (`Fits`: one fit, or `fit_many`'s) through one pipeline of stages, each
handing the next its record:

    compile_programs -> Programs    the exploration's and the solve's compiled programs
    place            -> starts      the starts, their spot cutoffs where the first start's cost is least
    explore          -> start       each fit's best start after a few steps on a coarse grid
    solve            -> Solved      every start solved on all the pixels
    search           -> Searched    the values the gradient does not see, searched between solves
    hold             -> [Held]      values near a bound held there and solved again, a small
                                    shininess tried at GL's 0, each fit's solution with the model
                                    and the unknowns' covariance there
    leave_out        -> [Held]      under a robust loss, the regions of outliers left out and
                                    the fits solved again (hold) without them
    finish           -> FitResult   values, standard errors, what the images do not determine

`run` is the pipeline; `fit` and `fit_many` make the batch and call it."""

import dataclasses
import time

import equinox as eqx
import numpy as np

from ._bounds import ROUNDS, held_limits, next_hold
from ._compression import compression_covariance
from ._evaluation import Evaluation, quality
from ._finer import discretisation_shift
from ._fits import Fits, Program
from ._options import FitOptions
from ._outliers import Outliers, find, fitted_rows, floor, left_out, without
from ._problem import Setup
from ._result import FitResult, Fitted, Quality, Stats, Uncertainty
from ._search import EXPLORE_STEPS, Trials, coarse, place_steps, search_and_solve
from ._solve import Solved, best_index, pick, recording
from ._solvers import solver_name
from ._uncertainty import Spread, cutoff_estimates, spread, standard_errors, verdict

ZERO_TRIED = 2.0  # a shininess fitted under this is tried at GL's 0 too (`at_zero`)


class Programs(eqx.Module):
    """A batch's compiled programs: the exploration of its starts (None with one start), the
    solve, and how long they took to compile."""

    explore: Program | None
    solve: Program
    compile_time: float


class Searched(eqx.Module):
    """The solve after the searches of the values the gradient does not see (as it was where
    there are none), the intervals those values lie in, the solver's message, and how many
    solves on the fitted pixels it took."""

    solved: Solved
    intervals: dict[str, tuple[float, float]]
    message: str
    solves: int = 1


class Held(eqx.Module):
    """One fit at its solution, the values near a bound held there: the solution (`Solved` of
    the one start), the model there, which unknowns are held (−1 at the low bound, +1 at the
    high, 0 free), the residuals and Jacobian in float64, the fitted values (path → value, in
    the free paths' order), the unknowns' covariance (`Spread`), and how many solves on the
    fitted pixels led to it."""

    solution: Solved
    evaluation: Evaluation
    hold: np.ndarray
    residual: np.ndarray
    jacobian: np.ndarray
    values: dict[str, np.ndarray]
    spread: Spread
    solves: int
    zero: dict[str, tuple[float, float]] = eqx.field(default_factory=dict)


class Run(eqx.Module):
    """How a batch ran: the solver's message, the time to compile its programs and to run a fit,
    and the cost per step (where the fit kept it)."""

    message: str
    compile_time: float
    run_time: float
    history: list[float]


def run(fits: Fits, optimiser, options: FitOptions) -> list[FitResult]:
    """Each fit of `fits` through the stages, solved with `optimiser`: one `FitResult` a fit."""
    with recording(options.verbose if fits.report else False) as (session, recorder):
        programs = compile_programs(fits, optimiser, options.max_steps, session)
        t0, trials = time.perf_counter(), Trials()
        starts = place(fits, trials)
        searched = search(fits, programs, solve(programs, explore(programs, starts)), solver_name(optimiser), trials)
        held = hold(fits, programs, searched.solved, searched.solves)
        found = [None] * len(held)
        if fits.setups[0].problem.loss != "linear":
            fits, held, found = leave_out(fits, programs, held)
        run_time = (time.perf_counter() - t0) / len(fits.setups)
    ran = Run(searched.message, programs.compile_time, run_time, list(recorder.costs))
    return [finish(*each, searched.intervals, ran) for each in zip(fits.setups, held, found)]


def compile_programs(fits: Fits, optimiser, max_steps: int, session: int) -> Programs:
    """The exploration of the starts, EXPLORE_STEPS on a coarse grid of the pixels (`coarse`),
    where there are several; and the solve, from the exploration's best (or the one start):
    each compiled once per structure."""
    t0 = time.perf_counter()
    count = fits.z_starts.shape[1]
    explorer = None
    if count > 1:
        explored = fits.layout(coarse([s.problem for s in fits.setups]))
        explorer = fits.program(
            explored, fits.z_starts, optimiser, EXPLORE_STEPS, f"the exploration of {count} starts", session
        )
    starts = fits.z_starts[:, :1] if explorer is not None else fits.z_starts
    solver = fits.program(fits.problem, starts, optimiser, max_steps, "the solve", session, fits.report)
    return Programs(explorer, solver, time.perf_counter() - t0)


def place(fits: Fits, trials: Trials) -> np.ndarray:
    """The starts (B, S, N): for a fit with stepwise values (spot cutoffs), each start's where
    the first start's cost is least (`place_steps`); else as they are."""
    if not fits.searched:
        return fits.z_starts
    return place_steps(fits.setups[0].problem, fits.z_starts[0], trials)[None]


def explore(programs: Programs, z_starts: np.ndarray) -> np.ndarray:
    """The starts the solve takes (B, S, N): each fit's best after the exploration, or all of
    them where there is none."""
    if programs.explore is None:
        return z_starts
    explored = programs.explore(z_starts)
    return explored.z[np.arange(len(z_starts)), best_index(explored.cost, np)][:, None]


def solve(programs: Programs, starts: np.ndarray) -> Solved:
    """Every start solved on all the pixels, the best one's residuals and Jacobian with them."""
    return programs.solve(starts)


def search(fits: Fits, programs: Programs, solved: Solved, message: str, trials: Trials) -> Searched:
    """For a fit with values the gradient does not see (spot cutoffs and axes), their searches
    alternated with the solve (`search_and_solve`), the points they price counted in `trials`;
    else the solve as it is."""
    if not fits.searched:
        return Searched(solved, {}, message)
    solves = [solved]

    def one(problem, starts):
        solves.append(programs.solve(starts[None], problem).map(lambda x: x[0]))
        return solves[-1]

    found, intervals = search_and_solve(
        fits.setups[0].problem, one, programs.solve.problem, solved.map(lambda x: x[0]), trials
    )
    return Searched(
        found.map(lambda x: x[None]),
        intervals,
        f"{message} (the last of its solves, between searches of the values the gradient does not see: "
        f"{trials.count} trial points)",
        len(solves),
    )


def hold(fits: Fits, programs: Programs, solved: Solved, solves: int, holds: np.ndarray | None = None) -> list[Held]:
    """Each fit's best start, then in at most ROUNDS rounds of the active set (`next_hold`) its
    values near a bound held there, those the KKT test lets go freed, and every fit of the batch
    solved again while any moved: each fit's steps those of all its solves (`solves` before);
    `holds`: the unknowns `solved` held (default: none)."""
    best = best_index(solved.cost, np)
    chosen = solved.map(lambda x: np.asarray(x)[np.arange(len(best)), best])
    holds = np.zeros(chosen.z.shape) if holds is None else holds
    held = _held(fits, holds, chosen, solved.at_solution if not np.any(holds) else None, solves)
    for _ in range(ROUNDS):
        moved = [next_hold(s.problem.parameters, h.hold, *_at_bounds(h)) for s, h in zip(fits.setups, held)]
        if all(np.array_equal(new, h.hold) and np.array_equal(z, h.solution.z) for (new, z), h in zip(moved, held)):
            break
        holds[: len(moved)] = [new for new, _ in moved]
        z_next = np.array(chosen.z)
        z_next[: len(moved)] = [z for _, z in moved]
        starts = np.broadcast_to(z_next[:, None], (len(z_next), programs.solve.starts, z_next.shape[1]))
        chosen = _again(programs, starts, holds, chosen)
        solves += 1
        held = _held(fits, holds, chosen, None, solves)
    return at_zero(fits, programs, holds, chosen, held)


def _again(programs: Programs, starts: np.ndarray, holds: np.ndarray, before: Solved) -> Solved:
    """The batch solved again from `starts` with `holds`, its steps counted after `before`'s."""
    again = programs.solve(starts, programs.solve.holding(holds)).map(lambda x: x[:, 0])
    return Solved(again.z, again.cost, again.result, before.steps + again.steps)


def at_zero(fits: Fits, programs: Programs, holds: np.ndarray, chosen: Solved, held: list[Held]) -> list[Held]:
    """Each fit whose free shininess ended under ZERO_TRIED solved again with it held at GL's
    bound 0, that solution kept where its cost is lower, with the value and cost it had above 0
    (`Held.zero`). At exactly 0 GL's specular term is another function (`_lighting.
    specular_factor`), not the limit of s → 0+, where x^s → 1 wherever x > 0: the image jumps
    there, so no solve reaches 0 from above."""
    owners = [p for p in fits.setups[0].problem.parameters for _ in range(p.transform.size)]
    trial = holds.copy()
    for k, h in enumerate(held):
        small = np.array([p.target.key == "shininess" and float(h.values[p.path]) < ZERO_TRIED for p in owners])
        trial[k] = np.where(small & (h.hold == 0), -1, h.hold)
    if np.array_equal(trial, holds):
        return held
    z = np.where(trial != holds, 0.0, chosen.z)
    starts = np.broadcast_to(z[:, None], (len(z), programs.solve.starts, z.shape[1]))
    tried = _held(fits, trial, _again(programs, starts, trial, chosen), None, held[0].solves + 1)
    out = []
    for k, (t, h) in enumerate(zip(tried, held)):
        moved = trial[k] != holds[k]
        if np.any(moved) and float(t.solution.cost) < float(h.solution.cost):
            above = {p.path: (float(h.values[p.path]), float(h.solution.cost)) for p, at in zip(owners, moved) if at}
            t = Held(t.solution, t.evaluation, t.hold, t.residual, t.jacobian, t.values, t.spread, t.solves, above)
        out.append(t if t.zero else h)
    return out


def leave_out(fits: Fits, programs: Programs, held: list[Held]) -> tuple[Fits, list[Held], list]:
    """Under a robust loss: each fit's regions of outliers at its solution (`_outliers.find`)
    left out (weight 0), and, where any fit has some, the batch solved again from its solutions,
    its held values held, and through the rounds of `hold`. Returns the fits as solved, their
    `Held` and the `Outliers` each left out."""
    found = [find(s.problem, h.evaluation.renders, floor(s)) for s, h in zip(fits.setups, held)]
    if not any(outliers.regions for outliers, _ in found):
        return fits, held, [None] * len(held)
    setups = [dataclasses.replace(s, problem=without(s.problem, drop)) for s, (_, drop) in zip(fits.setups, found)]
    problem = fits.layout([s.problem for s in setups])
    fits = dataclasses.replace(fits, setups=setups, problem=problem)
    solve = dataclasses.replace(programs.solve, problem=eqx.partition(problem, eqx.is_array)[0])
    programs = dataclasses.replace(programs, solve=solve)
    rows = [min(k, len(held) - 1) for k in range(len(fits.z_starts))]  # the batch's rows past the fits repeat the last
    holds = np.stack([held[k].hold for k in rows])
    z = np.stack([np.asarray(held[k].solution.z) for k in rows])
    starts = np.broadcast_to(z[:, None], (len(z), solve.starts, z.shape[1]))
    first = solve(starts, solve.holding(holds))
    before = np.stack([np.asarray(held[k].solution.steps) for k in rows])
    first = Solved(first.z, first.cost, first.result, np.asarray(first.steps) + before[:, None], first.at_solution)
    again = hold(fits, programs, first, held[0].solves + 1, holds)
    return fits, again, [outliers for outliers, _ in found]


def _held(fits: Fits, holds: np.ndarray, chosen: Solved, at_solution, solves: int) -> list[Held]:
    """Each fit's `Held` at its `chosen` solution (B, ...), the unknowns `holds` marks held,
    after `solves` solves."""
    held = []
    for k, (setup, evaluation) in enumerate(zip(fits.setups, fits.evaluations(holds, chosen.z, at_solution))):
        r, J = _as64(evaluation.residual), _as64(evaluation.jacobian)
        # in the order of the free paths, as D's rows are: a dict comes back from jit with its keys sorted
        values = {p.path: np.asarray(evaluation.values[p.path]) for p in setup.problem.parameters}
        rounding = setup.rounding if setup.eight_bit or setup.lossy else None
        compression = compression_covariance(setup, values, J)
        around = spread(*fitted_rows(setup.problem, rounding, r, J), holds[k], setup.scenes[0], values, compression)
        solution = Solved(*pick((chosen.z, chosen.cost, chosen.result, chosen.steps), k))
        held.append(Held(solution, evaluation, holds[k].copy(), r, J, values, around, solves))
    return held


def _at_bounds(held: Held) -> tuple:
    """`next_hold`'s view of a fit: z, r, J, D, the flat values and the unknowns' covariance, in
    float64; the covariance infinite at the values the images do not determine, which are not
    held."""
    cov = held.spread.cov.copy()
    cov[held.spread.undetermined] = np.inf
    values = np.concatenate([np.ravel(_as64(v)) for v in held.values.values()])
    return _as64(held.solution.z), held.residual, held.jacobian, _as64(held.evaluation.units), values, cov


def _as64(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def finish(setup: Setup, held: Held, found: Outliers | None, intervals: dict, ran: Run) -> FitResult:
    """A fit's `FitResult` from its `Held` solution: values, standard errors (and one-sided limits
    of the values held at a bound, intervals of the searched ones), what the images do not
    determine, the solve's outcome and the fitted render's quality, its outliers among them
    (those it left out, `found`, and those it kept)."""
    problem, evaluation, at_bound = setup.problem, held.evaluation, held.hold
    converged, message = verdict(held.solution.result, ran.message, held.residual, held.jacobian * (at_bound == 0))
    shift = lambda: discretisation_shift(
        problem, setup.scenes, evaluation.lighting, evaluation.renders, held.jacobian, at_bound
    )
    values = dict(held.values)
    stderr, entangled, mismatch, cov = standard_errors(held.spread, _as64(evaluation.units), values, shift)
    limits = held_limits(problem.parameters, at_bound, held.residual, held.jacobian, cov, stderr)
    lighting, words, intervals = cutoff_estimates(problem, intervals, values, stderr, limits, evaluation.lighting)
    for path, (above, cost) in held.zero.items():
        limits.pop(path, None)
        entangled = [e for e in entangled if not e.startswith(f"{path} does not change")]
        words.append(
            f"{path} is GL's 0, held at the bound: at exactly 0 the specular term is not the limit of s → 0+, "
            f"so the fit tried 0 itself; the cost there, {float(held.solution.cost):.6g}, is below the "
            f"{cost:.6g} of the best shininess above 0 ({above:.4g}); no error is given"
        )
    psnr, ssim, saturated = quality(setup, evaluation, held.residual, held.jacobian)
    outliers = left_out(found, find(problem, evaluation.renders, floor(setup))[0])
    r0 = _as64(evaluation.start_residual)
    solution = held.solution
    return FitResult(
        scene=setup.scenes[0].with_lighting(lighting),
        fitted=Fitted(values, stderr, setup.start_values),
        stats=Stats(
            converged=converged,
            message=message,
            num_steps=int(solution.steps),
            cost=float(solution.cost),
            start_cost=float(0.5 * r0 @ r0),
            residuals=int(sum(t.size for t in problem.targets)),
            starts=len(setup.z_starts),
            compile_time=ran.compile_time,
            run_time=ran.run_time,
            history=ran.history,
            solves=held.solves,
        ),
        quality=Quality(
            psnr,
            ssim,
            saturated,
            setup.eight_bit,
            setup.encoding,
            setup.lossy,
            outliers,
            converged and not outliers.pulling,
        ),
        uncertainty=Uncertainty(entangled + words, limits, intervals, mismatch),
        target=setup.shown,
    )
