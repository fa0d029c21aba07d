"""How a fit is solved: the options `fit` and `fit_many` share, and the solver they name."""

import dataclasses
from collections.abc import Callable

import optimistix as optx

from .._errors import ArgumentError
from .._target import check_encoding
from ._solvers import SOLVERS

LOSSES = ("linear", "huber", "cauchy")


@dataclasses.dataclass(frozen=True, kw_only=True)
class FitOptions:
    """The options of a fit, shared by `phongfit.fit` and `phongfit.fit_many`; each also takes
    them as keywords (`fit(scene, target, free, max_steps=50)`).

    **Arguments:**

    - `include_background`: fit the pixels no object covers too (to the clear colour); by
        default only the covered pixels are fitted.
    - `loss`: "linear" (least squares), or a robust "huber" or "cauchy" loss.
    - `loss_scale`: the robust loss's scale, in colour units.
    - `rtol`, `atol`: the solver's relative and absolute tolerances.
    - `max_steps`: the most solver steps, at least 1.
    - `starts`: how many starting points to solve from: with a positional light's position free
        8 by default (the scene's, then positions spread around the scene), else 1.
    - `seed`: the seed of the spread starts.
    - `verbose`: print a line per solver step; or a function, called with (step, cost) at each
        step instead (from the thread the fit runs in).
    - `history`: keep the cost per step (`FitResult.history`).
    - `encoding`: how the targets hold their colours: "linear" (compared as they are, as GL and
        phongfit write them) or "srgb" (linear values saved through the sRGB curve, as cameras
        and physically based renderers save PNGs: decoded before they are compared).
    - `lossy`: the targets are JPEGs (from a camera or the web; files, or arrays decoded from
        them): read them, and add their compression error to the standard errors (the fitted
        render compressed again with each file's own quantisation tables and chroma subsampling,
        or those estimated from an array). Without it a JPEG file is refused.
    """

    include_background: bool = False
    loss: str = "linear"
    loss_scale: float = 0.05
    rtol: float = 1e-7
    atol: float = 1e-9
    max_steps: int = 100
    starts: int | None = None
    seed: int = 0
    verbose: bool | Callable[[int, float], None] = False
    history: bool = False
    encoding: str = "linear"
    lossy: bool = False

    def __post_init__(self):
        if self.loss not in LOSSES:
            raise ArgumentError("loss", "", f"must be one of {', '.join(LOSSES)}; got {self.loss!r}")
        if not self.loss_scale > 0:
            raise ArgumentError("loss_scale", "", f"must be > 0; got {self.loss_scale}")
        if not (self.rtol >= 0 and self.atol >= 0):
            raise ArgumentError("rtol" if not self.rtol >= 0 else "atol", "", "must be >= 0")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ArgumentError("max_steps", "", f"must be a whole number, at least 1; got {self.max_steps!r}")
        check_encoding(self.encoding)
        if not isinstance(self.lossy, bool):
            raise ArgumentError("lossy", "", f"must be True or False; got {self.lossy!r}")
        if self.starts is not None and (not isinstance(self.starts, int) or self.starts < 1):
            raise ArgumentError("starts", "", f"must be a whole number, at least 1, or None; got {self.starts!r}")

    @classmethod
    def of(cls, options: "FitOptions | None", keywords: dict) -> "FitOptions":
        """`options` with `keywords` (FitOptions' field names) replacing its values."""
        fields = {f.name for f in dataclasses.fields(cls)}
        for name in keywords:
            if name not in fields:
                raise ArgumentError(name, "", f"is not an option of a fit; they are {', '.join(sorted(fields))}")
        if options is not None and not isinstance(options, cls):
            raise ArgumentError("options", "", f"must be a phongfit.FitOptions; got {type(options).__name__}")
        return dataclasses.replace(options or cls(), **keywords)


Solver = optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser


def solver_of(solver: "str | Solver", options: FitOptions) -> Solver:
    """The optimistix solver a fit uses: by name (with `options`' tolerances), or as given."""
    if isinstance(solver, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        return solver
    if solver not in SOLVERS:
        raise ArgumentError(
            "solver", "", f"must be one of {', '.join(SOLVERS)} or an optimistix solver; got {solver!r}"
        )
    return SOLVERS[solver](rtol=options.rtol, atol=options.atol)
