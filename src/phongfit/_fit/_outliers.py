"""Pixels a fit cannot explain: regions of a target that disagree with the fitted render far
beyond the noise (an object the scene does not have painted over part of the target, a
reflection, a sticker), found at a solution, said where they are, and, under a robust loss, left
out of the fit.

A pixel disagrees far beyond the noise when the RMS of its channels' residuals exceeds FAR times
the residuals' robust scale: 1.4826 times their median absolute deviation (σ for Gaussian noise,
and unmoved by up to half the pixels being outliers), but no less than an 8-bit step's rounding.
Such pixels form a region when they are connected (8-neighbours) and hold a CORE×CORE square: a
silhouette drawn a pixel off by another renderer is a thin line, not a region. Regions that
cover MOST of the fitted pixels are not outliers but a fit that fails (the scale is theirs)."""

import dataclasses

import jax
import numpy as np

from ._problem import Problem, Setup
from ._uncertainty import WIDENED

MAD_SIGMA = 1.4826  # σ of Gaussian noise per unit of its median absolute deviation
FAR = 5.0  # a pixel's RMS residual over this many robust scales is an outlier
CORE = 3  # a region holds at least one CORE×CORE square of outlying pixels
MOST = 0.5  # a share of the fitted pixels at which the regions are the fit's failure, not outliers
SUSPECT = 4 / 255  # colour units: a residual RMS over which a mismatch may hide outliers that pull the fit


@dataclasses.dataclass(frozen=True)
class Region:
    """A connected region of outlying pixels in view `view`: how many `pixels`, its bounding
    `box` in pixels (x from the left, y from the top, both ends included: x0, x1, y0, y1), and
    whether the fit left it out (`left_out`: a robust loss's fit solved again without it)."""

    view: int
    pixels: int
    box: tuple[int, int, int, int]
    left_out: bool = False

    def words(self, views: int) -> str:
        x0, x1, y0, y1 = self.box
        return f"{f'view {self.view} ' if views > 1 else ''}x {x0}-{x1}, y {y0}-{y1} ({self.pixels} pixels)"


@dataclasses.dataclass(frozen=True)
class Outliers:
    """The regions of the targets that disagree with the fit far beyond the noise: their `share`
    of the fitted pixels, the residuals' robust `scale` they were measured against, the
    `regions`, and the held values whose bound the other pixels do not support (`unsupported`:
    path → the components held at a bound only by the outliers' pull, which get no limit)."""

    share: float
    scale: float
    fitted: int
    views: int
    regions: tuple[Region, ...] = ()
    unsupported: dict[str, tuple[int, ...]] = dataclasses.field(default_factory=dict)

    @property
    def pulling(self) -> bool:
        """Whether some region is still in the fit, pulling its values."""
        return any(not r.left_out for r in self.regions)

    def words(self) -> list[str]:
        """The report's lines: where the regions are, what they do to the fit and what to do."""
        if not self.regions:
            return []
        count = sum(r.pixels for r in self.regions)
        where = "; ".join(r.words(self.views) for r in self.regions)
        said = (
            f"outliers: {count} of the {self.fitted} fitted pixels ({100 * self.share:.3g}%) disagree with the fit "
            f"far beyond the noise (RMS over {FAR:g}x the residuals' robust scale {self.scale:.3g}), in "
            f"{len(self.regions)} region{'s' if len(self.regions) > 1 else ''}: {where}; "
        )
        if not self.pulling:
            return [said + "left out: the robust loss's fit was solved again without them, as with a mask"]
        lines = [
            said + "something the scene does not have covers them (an object, a reflection), or the scene models them "
            "wrongly, and they pull every fitted value: NOT to be trusted. Leave them out with a mask (--mask, "
            'mask=) or fit with a robust loss (--loss cauchy, loss="cauchy"), which finds them and leaves them out'
        ]
        lines += [
            f"no limit: {path}[{', '.join(map(str, parts))}] is held at GL's bound by the outliers' pull: the other "
            "pixels alone would move it into the range, so no confidence limit is given"
            for path, parts in self.unsupported.items()
        ]
        return lines


def floor(setup: Setup) -> float:
    """The least residual scale of `setup`'s targets: an 8-bit step's rounding (its typical
    step/√12), on float targets too: a disagreement that no 8-bit image of the two would show is
    not one to leave pixels out for."""
    return float(np.median(setup.rounding.step)) / np.sqrt(12.0)


def scale(problem: Problem, renders, least: float) -> float:
    """The residuals' robust scale over the fitted pixels (weight > 0): 1.4826 times their
    median absolute deviation, at least `least`."""
    d = np.concatenate(
        [(np.asarray(f) - np.asarray(t))[np.asarray(w) > 0].ravel() for f, t, w in _views(problem, renders)]
    )
    if not len(d):
        return least
    return max(float(MAD_SIGMA * np.median(np.abs(d - np.median(d)))), least)


def _views(problem: Problem, renders):
    return zip(renders, problem.targets, problem.weights)


def find(problem: Problem, renders, least: float) -> tuple[Outliers, list[np.ndarray]]:
    """The `Outliers` of the fitted `renders` (each view's colours at its fitted pixels, (P, 3))
    against `problem`'s targets, the pixels of weight 0 not counted; and for each view which of
    its fitted pixels to leave out: the regions' pixels and their neighbours (a region's edge
    disagrees too, if less)."""
    from skimage.measure import label, regionprops
    from skimage.morphology import dilation, opening

    sigma, square = scale(problem, renders, least), np.ones((CORE, CORE), bool)
    regions, drop, fitted = [], [], 0
    for v, ((f, t, w), model, pixels) in enumerate(zip(_views(problem, renders), problem.models, problem.pixels)):
        height, width = model.renderer.shape
        kept, pixels = np.asarray(w) > 0, np.asarray(pixels)
        fitted += int(kept.sum())
        far = kept & (np.mean((np.asarray(f) - np.asarray(t)) ** 2, axis=1) > (FAR * sigma) ** 2)
        image = np.zeros(height * width, bool)
        image[pixels[far]] = True
        labels = label(image.reshape(height, width), connectivity=2)
        cores = np.unique(labels[opening(labels > 0, square)])
        found = np.isin(labels, cores[cores > 0])
        for region in regionprops(label(found, connectivity=2)):
            y0, x0, y1, x1 = region.bbox
            regions.append(Region(v, int(region.area), (int(x0), int(x1 - 1), int(y0), int(y1 - 1))))
        drop.append(dilation(found, square).ravel()[pixels] & kept)
    share = sum(r.pixels for r in regions) / max(fitted, 1)
    if share >= MOST:  # the median of the residuals is then the regions': no scale to measure them by
        return Outliers(0.0, sigma, fitted, len(problem.pixels)), [np.zeros_like(d) for d in drop]
    return Outliers(share, sigma, fitted, len(problem.pixels), tuple(regions)), drop


def left_out(found: Outliers | None, now: Outliers) -> Outliers:
    """The `Outliers` of a fit that left out the regions `found` (None: none) and then found those
    of `now` among the pixels it kept."""
    if found is None or not found.regions:
        return now
    regions = tuple(dataclasses.replace(r, left_out=True) for r in found.regions) + now.regions
    share = sum(r.pixels for r in regions) / max(found.fitted, 1)
    return dataclasses.replace(found, share=share, regions=regions)


def without(problem: Problem, drop: list[np.ndarray]) -> Problem:
    """`problem` with the pixels `drop` marks in each view given weight 0: no longer fitted."""
    put = lambda w, d: jax.device_put(np.where(d, 0.0, np.asarray(w)).astype(w.dtype), w.sharding)
    return dataclasses.replace(problem, weights=tuple(put(w, d) for w, d in zip(problem.weights, drop)))


def suspect(result) -> bool:
    """Whether a least-squares fit's outcome calls for the robust check (`check`): outliers found
    at its solution, or a model mismatch (errors widened over WIDENED) with residuals over
    SUSPECT in RMS, far above what a target the model nearly explains leaves."""
    rms = np.sqrt(2 * result.cost / max(result.residuals, 1))
    mismatch = result.mismatch is not None and result.mismatch.widened > WIDENED
    return (result.outliers is not None and bool(result.outliers.regions)) or (mismatch and rms > SUSPECT)


def check(result, setup: Setup, options, solve):
    """A least-squares fit's `result` (of `setup`, with `options`), where it is `suspect`,
    checked by the same fit under the Cauchy loss, `solve(setup, options)` (its outliers found
    and left out): where that found regions, they are `result`'s outliers, pulling it, and
    `result`'s one-sided limits lose the components the robust fit does not hold at their bound
    (those bounds are the outliers' doing). Otherwise `result` as it is."""
    if options.loss != "linear" or not suspect(result):
        return result
    robust = dataclasses.replace(options, loss="cauchy", verbose=False, history=False)
    clean = solve(dataclasses.replace(setup, problem=dataclasses.replace(setup.problem, loss="cauchy")), robust)
    if clean.outliers is None or not clean.outliers.regions:
        return result
    limits, parts = {}, {}
    for path, limit in result.limits.items():
        limit = np.array(limit, dtype=np.float64)
        held = ~np.isnan(limit.reshape(-1))
        there = np.ravel(clean.limits.get(path, np.full(limit.shape, np.nan)))
        free = np.flatnonzero(held & np.isnan(there))
        limit.reshape(-1)[free] = np.nan
        limits[path] = limit
        if len(free):
            parts[path] = tuple(int(k) for k in free)
    regions = tuple(dataclasses.replace(r, left_out=False) for r in clean.outliers.regions)
    outliers = dataclasses.replace(clean.outliers, regions=regions, unsupported=parts)
    return dataclasses.replace(
        result,
        quality=dataclasses.replace(result.quality, outliers=outliers, trusted=False),
        uncertainty=dataclasses.replace(result.uncertainty, limits=limits),
    )


def fitted_rows(problem: Problem, rounding, r, J):
    """`problem`, r, J and its targets' `rounding` (as `spread` takes them) cut to the pixels of weight > 0, for the
    covariance: the pixels left out are no data, and count in none of its sums."""
    keep = [np.asarray(w) > 0 for w in problem.weights]
    if all(k.all() for k in keep):
        return problem, r, J, rounding
    cut = lambda xs: tuple(np.asarray(x)[k] for x, k in zip(xs, keep))
    trimmed = dataclasses.replace(
        problem,
        targets=cut(problem.targets),
        pixels=cut(problem.pixels),
        sources=cut(problem.sources),
        weights=cut(problem.weights),
    )
    rows_kept = np.concatenate([np.repeat(k, 3) for k in keep])
    if rounding is not None:
        rounding = dataclasses.replace(rounding, held=cut(rounding.held), step=rounding.step[rows_kept])
    return trimmed, r[rows_kept], J[rows_kept], rounding
