"""A batch of fits as their compiled programs take them: one fit, its pixels perhaps split among
devices, or many fits of one structure stacked along a leading axis, the batch perhaps split
among devices. On the host every array carries the batch's axis either way (B = 1 for one fit),
so that the stages (`_pipeline`) are the same code for both."""

import dataclasses
import functools
from collections.abc import Callable

import equinox as eqx
import jax
import numpy as np

from ._devices import shard_pixels, sharding, stacked
from ._evaluation import Evaluation, evaluate, evaluate_batch, own_rows, unpadded
from ._options import FitOptions
from ._problem import Problem, Setup, holding
from ._solve import Solved, compiled_solver


class Program(eqx.Module):
    """A compiled solve of a batch of fits (`compiled_solver`) and the arrays of the problem it
    was compiled for. Called with starts on the host, (B, S, N), it returns their `Solved`,
    read back to the host, with the batch's axis (`at_solution` as the program gives it)."""

    compiled: Callable
    problem: Problem
    starts: int
    batched: bool
    put: Callable
    session: int

    def __call__(self, starts: np.ndarray, problem: Problem | None = None) -> Solved:
        """The solve from `starts`, of `problem` (default: the one compiled for)."""
        z = self.put(starts if self.batched else starts[0])
        solved = self.compiled((self.problem if problem is None else problem, z), self.session).on_host()
        return solved if self.batched else solved.map(lambda x: x[None])

    def holding(self, holds: np.ndarray) -> Problem:
        """The problem with the unknowns `holds` marks, a row per fit, held at their bounds."""
        return holding(self.problem, holds if self.batched else holds[0])


@dataclasses.dataclass(frozen=True)
class Fits:
    """Fits solved together: their setups, the `problem` the programs solve (one fit's, or the
    batch's stacked), every fit's starts on the host (B, S, N; rows past the fits repeat the
    last, to fill the devices), the first of each on the device (what the evaluation measures
    from), how arrays are put on the devices, whether the programs report their steps and say
    that they compile, and whether a search fits some values."""

    setups: list[Setup]
    layout: Callable[[list[Problem]], Problem]  # the fits' problems as the programs take them
    problem: Problem
    z_starts: np.ndarray
    z0: jax.Array
    put: Callable
    batched: bool
    report: bool = False
    announce: bool = False
    searched: bool = False

    def program(
        self,
        problem: Problem,
        starts: np.ndarray,
        solver,
        max_steps: int,
        what: str,
        session: int,
        report: bool = False,
    ) -> Program:
        """The compiled solve of `problem` from starts shaped as `starts`, reporting its steps to
        `session` where `report`; `what`: its name in the lines that say it compiles."""
        z = self.put(starts if self.batched else starts[0])
        announce = what if self.announce else None
        compiled, (dynamic, _) = compiled_solver(problem, z, solver, max_steps, report, self.batched, announce)
        return Program(compiled, dynamic, starts.shape[1], self.batched, self.put, session)

    def evaluations(self, holds: np.ndarray, z: np.ndarray, at_solution=None) -> list[Evaluation]:
        """Each fit's `Evaluation` at its z (B, N), the unknowns `holds` marks held; `at_solution`:
        the residuals and Jacobian there as the solve gave them (None: evaluated)."""
        if not self.batched:
            setup = self.setups[0]
            if at_solution is not None and self.problem is not setup.problem:  # padded for the devices
                rows = own_rows(setup.problem, self.problem)
                at_solution = tuple(np.asarray(x)[rows] for x in at_solution)
            return [evaluate(holding(setup.problem, holds[0]), z[0], self.z0, at_solution)]
        evaluation = jax.device_get(evaluate_batch(holding(self.problem, holds), z, self.z0, at_solution))
        return [unpadded(evaluation, k, s.problem, self.problem) for k, s in enumerate(self.setups)]


def one_fit(setup: Setup, options: FitOptions, devices, searched: bool) -> Fits:
    """One fit as a batch of one: its pixels split among `devices` (None: one device)."""
    layout = (lambda ps: ps[0]) if devices is None else (lambda ps: shard_pixels(ps[0], devices))
    return Fits(
        [setup],
        layout,
        layout([setup.problem]),
        setup.z_starts[None],
        jax.device_put(setup.z_starts[0]),
        jax.device_put,
        batched=False,
        report=bool(options.verbose) or options.history,
        announce=bool(options.verbose),
        searched=searched,
    )


def many_fits(setups: list[Setup], devices) -> Fits:
    """Fits of one structure as one batch, split among `devices` (None: one device)."""
    problems, batch = stacked([s.problem for s in setups], devices)
    starts = np.stack([setups[min(k, len(setups) - 1)].z_starts for k in range(batch)])
    put = functools.partial(jax.device_put, device=None if devices is None else sharding(devices))
    return Fits(setups, lambda ps: stacked(ps, devices)[0], problems, starts, put(starts[:, 0]), put, batched=True)
