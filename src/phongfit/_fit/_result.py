"""What a fit found, how well the images determine it, and its report."""

import dataclasses
import os
import pathlib

import numpy as np

from .._display import figure_png, write_figure
from .._plain import fields
from .._scene import Scene
from ._outliers import Outliers
from ._uncertainty import Mismatch


@dataclasses.dataclass(frozen=True)
class Fitted:
    """The fitted `values`, their standard errors `stderr` and the `start` values (path → value in
    the scene file's units), and, for a light's frame fitted as a choice, each frame's cost
    (`hypotheses`)."""

    values: dict[str, np.ndarray]
    stderr: dict[str, np.ndarray]
    start: dict[str, np.ndarray]
    hypotheses: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Stats:
    """How the solve went: whether it `converged` and why it stopped (`message`), its steps
    (`num_steps`: the steps of all its `solves` on the fitted pixels), the cost ½Σr² at the end
    and at the start over the `residuals`, how many `starts` it tried, the time it took to
    compile and to run, and the cost after each step (`history`, where kept: `num_steps` of
    them)."""

    converged: bool
    message: str
    num_steps: int
    cost: float
    start_cost: float
    residuals: int
    starts: int
    compile_time: float
    run_time: float
    history: list[float] = dataclasses.field(default_factory=list)
    solves: int = 1


@dataclasses.dataclass(frozen=True)
class Quality:
    """How the fitted render matches the target (`psnr`, `ssim`, what `saturated`, the regions
    that disagree with it far beyond the noise, `outliers`, and whether the answer may be used,
    `trusted`: the solver converged and no outliers pull it), and how the targets were read
    (`eight_bit`, `encoding`, and `lossy`: as JPEGs, their compression in the errors)."""

    psnr: float
    ssim: float
    saturated: dict[str, int]
    eight_bit: bool
    encoding: str = "linear"
    lossy: bool = False
    outliers: Outliers | None = None
    trusted: bool = True


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """What the images do not determine: in words (`entangled`), the one-sided `limits` of the
    values held at a bound, the `intervals` of the stepwise values, and how far the residuals
    are from independent noise (`mismatch`)."""

    entangled: list[str]
    limits: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    intervals: dict[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    mismatch: Mismatch | None = None


def _read(record: str, name: str) -> property:
    return property(lambda self: getattr(getattr(self, record), name), doc=f"`{record}.{name}`")


# to_dict()'s keys, in order
FIELDS = (
    *("values", "stderr", "start", "converged", "message", "num_steps", "cost", "start_cost", "residuals"),
    *("starts", "compile_time", "run_time", "psnr", "ssim", "saturated", "entangled", "eight_bit", "history"),
    *("hypotheses", "intervals", "limits", "mismatch", "encoding", "lossy", "solves", "outliers", "trusted"),
)


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What a fit found, and how well the images determine it: the fitted `scene`, and four
    records, `fitted` (`Fitted`), `stats` (`Stats`), `quality` (`Quality`) and `uncertainty`
    (`Uncertainty`), whose fields it also has, read-only, under their own names.

    `values` and `stderr` map each free path to its fitted value and standard error in the scene
    file's units; `cost` is ½Σr² over the fitted pixels (RGB, [0, 1] units); `entangled` lists,
    in words, what the images could not separate. A value the fit holds at a bound of GL's
    range (a colour at 0, a shininess at 128) has no symmetric error: its `stderr` is NaN and
    `limits` holds its one-sided 95 % confidence limit (NaN at a path's free components).
    `mismatch` says how far the residuals are from independent noise, and how much that widened
    the standard errors. `outliers` holds the regions of the targets that disagree with the fit far
    beyond the noise (an object the scene does not have painted over them); while they are in the
    fit (not left out by a robust loss) they pull every value, and `trusted` is False, as it is
    when the solver did not converge. `encoding` is how the targets were read ("linear" or
    "srgb"), `lossy` whether as JPEGs (their compression in the errors); `target` is the first
    view's target as the fit compared it (decoded, (H, W, 3)). In a notebook a result shows as
    its `figure`.
    """

    scene: Scene
    fitted: Fitted
    stats: Stats
    quality: Quality
    uncertainty: Uncertainty
    target: np.ndarray | None = dataclasses.field(default=None, repr=False, compare=False)

    values = _read("fitted", "values")
    stderr = _read("fitted", "stderr")
    start = _read("fitted", "start")
    hypotheses = _read("fitted", "hypotheses")
    converged = _read("stats", "converged")
    message = _read("stats", "message")
    num_steps = _read("stats", "num_steps")
    cost = _read("stats", "cost")
    start_cost = _read("stats", "start_cost")
    residuals = _read("stats", "residuals")
    starts = _read("stats", "starts")
    compile_time = _read("stats", "compile_time")
    run_time = _read("stats", "run_time")
    history = _read("stats", "history")
    solves = _read("stats", "solves")
    psnr = _read("quality", "psnr")
    ssim = _read("quality", "ssim")
    saturated = _read("quality", "saturated")
    eight_bit = _read("quality", "eight_bit")
    encoding = _read("quality", "encoding")
    lossy = _read("quality", "lossy")
    outliers = _read("quality", "outliers")
    trusted = _read("quality", "trusted")
    entangled = _read("uncertainty", "entangled")
    limits = _read("uncertainty", "limits")
    intervals = _read("uncertainty", "intervals")
    mismatch = _read("uncertainty", "mismatch")

    def report(self) -> str:
        """A Ceres-style summary: parameters, then the solve, then what to watch."""
        lines = [f"{'parameter':<44} {'start':>24} {'fitted':>24} {'± stderr':>22}"]
        for path, value in self.values.items():
            error = _fmt_error(self.stderr[path], self.limits.get(path), value)
            lines.append(f"{path:<44} {_fmt(self.start[path]):>24} {_fmt(value):>24} {error:>22}")
        lines += [
            "",
            (
                f"solver: {self.message}; {'converged' if self.converged else 'NOT converged'} "
                f"in {self.num_steps} steps{f' over {self.solves} solves' if self.solves > 1 else ''} "
                f"(best of {self.starts} start{'s' if self.starts > 1 else ''})"
                + ("; NOT to be trusted: outliers pull it (below)" if self.converged and not self.trusted else "")
            ),
            f"evaluations: {self.num_steps + self.solves} residual vectors and "
            + (
                "gradients (reverse mode)"
                if self.message.startswith("BFGS")
                else "Jacobians (each one linearisation, one JVP per unknown)"
            ),
            f"cost ½Σr²: {self.start_cost:.6g} -> {self.cost:.6g} over {self.residuals} residuals"
            + (" (8-bit target: errors include the quantisation floor)" if self.eight_bit else "")
            + (" (JPEG target: errors include its compression)" if self.lossy else "")
            + ("; targets decoded from sRGB" if self.encoding == "srgb" else ""),
            f"time: compile {self.compile_time:.2f} s, solve {self.run_time:.3f} s",
            f"fitted render vs target: PSNR {self.psnr:.2f} dB, SSIM {self.ssim:.4f}",
        ]
        if self.saturated["clamped"] or self.saturated["stuck"]:
            lines.append(
                f"saturated: {self.saturated['clamped']} lit colour channels clamped at 1 in the fit carry no "
                f"gradient; {self.saturated['stuck']} residuals still off by over half an 8-bit step have no "
                "gradient to move them"
            )
        lines += self.outliers.words() if self.outliers is not None else []
        lines += [f"not determined: {e}" for e in self.entangled]
        if self.mismatch is not None and self.mismatch.words():
            lines.append(self.mismatch.words())
        lines += [
            f"at the bound: {path}{_components(limit)} held at GL's bound, where the cost rises into the valid "
            "range; ≤ (≥) gives its one-sided 95% upper (lower) confidence limit, not a ± error"
            for path, limit in self.limits.items()
            if not np.all(np.isnan(limit))
        ]
        for path, costs in self.hypotheses.items():
            best, *others = sorted(costs, key=costs.get)
            lines.append(
                f"{path}: {best!r} explains the images (cost {costs[best]:.4g}); "
                + "; ".join(f"{o!r} leaves {costs[o]:.4g} ({costs[o] / max(costs[best], 1e-300):.3g}x)" for o in others)
            )
        return "\n".join(lines)

    def estimate(self, path: str) -> str:
        """`path`'s fitted value ± its standard error (or one-sided limit), as the report writes them."""
        value = self.values[path]
        return f"{_fmt(value)} ± {_fmt_error(self.stderr[path], self.limits.get(path), value)}"

    def to_dict(self) -> dict:
        """The result as JSON data (the fitted scene and the target left out: `phongfit.save_scene`
        writes the scene)."""
        return fields(self, FIELDS)

    def plot(self, path: str | os.PathLike, target=None, force: bool = False) -> pathlib.Path:
        """Write `figure` as a PNG, atomically; an existing file is kept unless `force`. `target`
        (a file or an array) replaces the first view's target as the fit read it."""
        return write_figure(self.figure(target), path, force)

    def figure(self, target=None):
        """A matplotlib `Figure` of the first view: target, fitted render, signed residual (RGB
        mean, diverging) and the cost per step."""
        from matplotlib.figure import Figure

        from .._render import render
        from .._target import load_target

        fitted = render(self.scene)[..., :3]
        target = self.target if target is None else load_target(target, self.scene, self.encoding, self.lossy)[0]
        residual = (fitted - target).mean(axis=-1)
        limit = max(float(np.abs(residual).max()), 1e-12)
        figure = Figure(figsize=(16, 4.2))
        axes = figure.subplots(1, 4)
        for ax, image, title in zip(axes[:2], (target, fitted), ("target", "fit")):
            ax.imshow(np.clip(image, 0, 1))
            ax.set_title(title)
            ax.axis("off")
        shown = axes[2].imshow(residual, cmap="RdBu_r", vmin=-limit, vmax=limit)
        axes[2].set_title("fit − target (RGB mean)")
        axes[2].axis("off")
        figure.colorbar(shown, ax=axes[2], fraction=0.046)
        axes[3].semilogy(np.arange(1, len(self.history) + 1), np.maximum(self.history, 1e-30), marker=".")
        axes[3].set_xlabel("step")
        axes[3].set_ylabel("cost ½Σr²")
        axes[3].set_title(f"{self.num_steps} steps, PSNR {self.psnr:.1f} dB")
        figure.tight_layout()
        return figure

    def _repr_png_(self) -> bytes:
        return figure_png(self.figure())


def _fmt_error(stderr, limit, value) -> str:
    """The ± column: standard errors, and at held components their one-sided limit (≤ above a
    low bound, ≥ below a high one), or "no limit" where the outliers alone hold it there."""
    if limit is None:
        return _fmt(stderr)
    errors, limits, values = (np.ravel(np.asarray(x, dtype=np.float64)) for x in (stderr, limit, value))
    cell = lambda e, b, v: (
        f"{'≤' if b >= v else '≥'}{b:.4g}" if not np.isnan(b) else "no limit" if np.isnan(e) else f"{e:.4g}"
    )
    cells = [cell(e, b, v) for e, b, v in zip(errors, limits, values)]
    return cells[0] if np.ndim(value) == 0 else "[" + ", ".join(cells) + "]"


def _components(limit) -> str:
    """Which components of a value are held, as indices ("" for a scalar)."""
    if np.ndim(limit) == 0:
        return ""
    return "[" + ", ".join(str(k) for k in np.flatnonzero(~np.isnan(np.ravel(limit)))) + "]"


def _fmt(value) -> str:
    if isinstance(value, str):
        return repr(value)
    value = np.asarray(value)
    if value.ndim == 0:
        return f"{float(value):.6g}"
    return "[" + ", ".join(f"{x:.4g}" for x in value) + "]"
