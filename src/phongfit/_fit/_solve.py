"""The multi-start solve as one compiled XLA program (`compiled_solver`) around one call of
optimistix's least squares (`least_squares`), and the cost per step sent back to the fit that
asked for it."""

import contextlib
import contextvars
import functools
import itertools
import threading
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .. import _programs
from .._compile import PROGRAMS, announced, structure
from ._problem import Problem
from ._solvers import StopWhenStationary, keeping_costs, last_accepted


class Recorder:
    """One fit's cost per solver step, as its compiled solves send them (and printed, if `echo`,
    or passed to `echo(step, cost)` where it is a function). The steps of a fit's solves are
    numbered on from one solve to the next, so that the fit's k-th step, its k-th cost and its
    k-th progress line are one step: `num_steps` in all."""

    def __init__(self, echo):
        self.echo = echo
        self.costs: list[float] = []
        self.taken = 0  # the steps of this fit's solves that have returned

    def step(self, step, cost) -> None:
        """A solve's step `step` (its own count) taken: the cost at its last accepted point."""
        number = int(np.max(np.asarray(step)))
        if number == 0:  # no accepted step yet: its cost is a placeholder
            return
        self._record(self.taken + number, float(np.min(np.asarray(cost))))

    def solved(self, steps, cost) -> None:
        """A solve returned after `steps` steps at `cost`: its last step, and the count the next
        solve's steps go on from."""
        number = int(np.max(np.asarray(steps)))
        if number:
            self._record(self.taken + number, float(np.min(np.asarray(cost))))
        self.taken += number

    def _record(self, number: int, cost: float) -> None:
        self.costs.append(cost)
        if callable(self.echo):
            self.echo(number, cost)
        elif self.echo:
            print(f"  step {number:4d}  cost {cost:.6g}", flush=True)


# The running fits that asked for their steps, by the session number each passes to its
# compiled program: one program serves every fit of its structure, in any thread.
_RECORDERS: dict[int, Recorder] = {}
_SESSIONS = itertools.count(1)
_LOCK = threading.Lock()


@contextlib.contextmanager
def recording(echo):
    """A session number for one solve, and the `Recorder` its steps reach while it runs."""
    recorder, session = Recorder(echo), next(_SESSIONS)
    with _LOCK:
        _RECORDERS[session] = recorder
    try:
        yield session, recorder
    finally:
        with _LOCK:
            del _RECORDERS[session]


def _recorder(session) -> Recorder | None:
    with _LOCK:
        return _RECORDERS.get(int(np.max(np.asarray(session))))


def _deliver(session, step, cost) -> None:
    recorder = _recorder(session)
    if recorder is not None:
        recorder.step(step, cost)


def _closing(program):
    """`program`, which reports its steps, telling its session's recorder when it returns how
    many it took, and the cost after the last (the solution's: neither optimistix's hook nor the
    kept costs see it, as both give the cost before each step)."""

    def ended(dynamic, session) -> Solved:
        solved = program(dynamic, session)
        recorder = _recorder(session)
        if recorder is not None:
            recorder.solved(solved.steps, solved.cost)
        return solved

    return ended


_LIVE = contextvars.ContextVar("live_steps", default=False)


@contextlib.contextmanager
def live_steps():
    """Within it, the fits of this thread (or task) that report their steps send each one to the
    host as it is taken, from the thread XLA calls back in, instead of all of them when the solve
    returns: for a long-lived process, whose in-memory cache keeps the compiled solve, since
    JAX's persistent cache keeps no program that calls back to Python."""
    token = _LIVE.set(True)
    try:
        yield
    finally:
        _LIVE.reset(token)


def _replay(program):
    """`program`, whose solver kept each start's cost before each step (`keeping_costs`), sending
    them to its session's recorder when it returns, as optimistix's verbose hook would have sent
    them step by step: at step k the least over the starts of the cost then, a start that has
    stopped (after n steps) counting with its final cost."""

    def run(dynamic, session) -> Solved:
        solved, before = program(dynamic, session)
        before, final, n = np.asarray(before), np.asarray(solved.cost), np.asarray(solved.steps)
        for k in range(1, int(n.max(initial=0))):
            _deliver(session, k, np.min(np.where(k < n, before[:, k], final)))
        return solved

    return run


def _reporting(solver, session):
    """`solver` with optimistix's per-step `verbose` hook sending each step's cost, with the
    session number, to the host: a round trip per step, so only when the steps are wanted, and
    only for solvers that cannot keep them in their state (`keeping_costs`) and under
    `live_steps`: JAX's persistent cache keeps no program that calls back to Python."""

    def hook(**info) -> None:
        cost = info.get("loss_last_accepted_step", info.get("loss", (None, None)))[1]
        if cost is not None:
            jax.debug.callback(_deliver, session, info["num_steps"][1], cost)

    inner = (lambda s: s.solver.verbose) if isinstance(solver, StopWhenStationary) else (lambda s: s.verbose)
    try:
        return eqx.tree_at(inner, solver, hook)
    except AttributeError:  # a solver of the caller's with no verbose hook: its steps are not reported
        return solver


class Solved(eqx.Module):
    """What a solve found, start by start: the solution `z`, its cost ½‖r‖², optimistix's
    `result` and the number of `steps`; and `at_solution`, the residuals and their Jacobian at
    the best start's solution (None where they are not known: a search moved it)."""

    z: Float[Array, "*starts N"]
    cost: Float[Array, "*starts"]
    result: optx.RESULTS
    steps: Array
    at_solution: tuple[Float[Array, " M"], Float[Array, "M N"]] | None = None

    def map(self, f) -> "Solved":
        """`f` applied to `z`, `cost`, `result` and `steps` (each a leading axis of starts, or of
        fits), `at_solution` kept as it is."""
        z, cost, result, steps = jax.tree_util.tree_map(f, (self.z, self.cost, self.result, self.steps))
        return Solved(z, cost, result, steps, self.at_solution)

    def on_host(self) -> "Solved":
        """`z`, `cost`, `result` and `steps` read back to the host, which picks among them;
        `at_solution` left on the device, where the evaluation takes it."""
        return Solved(*jax.device_get((self.z, self.cost, self.result, self.steps)), self.at_solution)


def least_squares(problem: Problem, solver, z, max_steps: int) -> tuple[Solved, Any]:
    """One solve of `problem` by optimistix from `z`, in at most `max_steps` steps: its `Solved`,
    with the residuals and Jacobian at its solution, and the solver's final state."""
    solution = optx.least_squares(problem, solver, z, max_steps=max_steps, throw=False)
    r, jacobian = _at_solution(problem, solution)
    solved = Solved(solution.value, 0.5 * jnp.sum(r * r), solution.result, solution.stats["num_steps"], (r, jacobian))
    return solved, solution.state


def _solve_starts(dynamic, session, *, static, solver, max_steps: int, report: bool, keeper):
    """Every start of a problem solved (`least_squares`), in one program: the `Solved` of each,
    with the best one's residuals and Jacobian (and, with a `keeper`, each start's costs before
    each step)."""
    problem, z_starts = eqx.combine(dynamic, static)
    optimiser = keeper if keeper is not None else _reporting(solver, session) if report else solver

    def from_start(z):
        solved, state = least_squares(problem, optimiser, z, max_steps)
        return solved, state.costs if keeper is not None else None

    if len(z_starts) == 1:  # batching the solver's loop would cost a third of its tracing and compiling
        solved, before = from_start(z_starts[0])
        solved, before = solved.map(lambda x: x[None]), jax.tree_util.tree_map(lambda x: x[None], before)
    else:
        solved, before = jax.vmap(from_start)(z_starts)
        at_best = jax.tree_util.tree_map(lambda x: x[best_index(solved.cost)], solved.at_solution)
        solved = Solved(solved.z, solved.cost, solved.result, solved.steps, at_best)
    return (solved, before) if keeper is not None else solved


def compiled_solver(
    problem: Problem, z_starts, solver, max_steps: int, report: bool, batched: bool = False, announce: str | None = None
):
    """The whole multi-start solve as one compiled XLA program (`_solve_starts`), compiled once
    per structure (parameters, scene layout, shapes, shardings, the solver and whether it
    reports its steps): a new target or start re-uses it. Called with `(dynamic, session)`, it
    returns the `Solved` of every start. `batched`: `problem` and `z_starts` carry a leading
    axis of independent fits, all solved in the one program. `announce`: what to call the
    program in the lines that say it is compiled, and in how long (none when it is None).
    Returns the program and `dynamic`, the arrays of `(problem, z_starts)` it takes."""
    dynamic, key = structure((problem, z_starts))
    keeper = keeping_costs(solver, max_steps) if report and not batched and not _LIVE.get() else None
    program = functools.partial(
        _solve_starts, static=key[0], solver=solver, max_steps=max_steps, report=report, keeper=keeper
    )
    program = jax.vmap(program, in_axes=(0, None)) if batched else program
    key = ("solve", key, _solver_key(solver), max_steps, report, keeper is None, batched)

    def build():
        args = (dynamic, np.int32(0))
        if report and keeper is None:  # it calls back to Python, which no cache keeps
            return jax.jit(program).lower(*args).compile()
        return _programs.compiled(key, program, args)

    compiled = PROGRAMS.get(key, lambda: announced(build, announce))
    compiled = _replay(compiled) if keeper is not None else compiled
    return (_closing(compiled) if report else compiled), dynamic


def _solver_key(solver):
    """The solver by value: its static parts, and its arrays' contents (a Gauss–Newton line
    search holds its step size as one), which the program is compiled with as constants."""
    arrays, key = structure(solver)
    return key, tuple(np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(arrays))


def _at_solution(problem: Problem, solution: optx.Solution) -> tuple[Float[Array, " M"], Float[Array, "M N"]]:
    """The residuals r and their Jacobian J at the solution. The Gauss–Newton solvers (lm,
    dogleg, gauss-newton) hold both for their last accepted point, which is the solution: J is
    read from its linearisation, J·(m ⊙ ż) (`_through_jacobian`), at the unit vectors, with no
    render traced or compiled again. BFGS holds only the cost's gradient: r and J are evaluated."""
    f_info = last_accepted(solution.state)
    if isinstance(f_info, optx.FunctionInfo.ResidualJac):
        return f_info.residual, f_info.jac.as_matrix()
    return problem.residuals(solution.value), jax.jacfwd(problem.residuals)(solution.value)


def best_index(costs, xp=jnp):
    """The index of the least finite cost (along the last axis): `xp` is jax.numpy in a traced
    program, numpy on the host (where jax.numpy would compile a program per operation)."""
    return xp.argmin(xp.where(xp.isfinite(costs), costs, xp.inf), axis=-1)


def pick(results, index):
    """One solve's outcome (optimistix RESULTS among them) from a batch of them, on the host, as
    0-d arrays (RESULTS has no message for a NumPy scalar)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(np.asarray(x)[index]), results)
