"""Values on GL's bounds (a colour or an attenuation at 0, a shininess at 0 or 128): which
unknowns a fit holds at a bound, the KKT test that lets a held one go, and the one-sided
confidence limit of each held value.

A bounded value is decode(z) of an unbounded unknown (`_transforms`), which reaches its bound
only as z → ±∞: a solver crawls toward it with a vanishing slope. So a fit whose values end
near a bound holds them there (`Problem.hold`) and solves again for the rest, an active set
on top of the unconstrained solver, and lets a held value go when the cost falls into the
valid range (the KKT condition fails)."""

import numpy as np

from .._params import Parameter

# A value is held when the Gauss–Newton step in its own units would bring it within this many
# standard errors of a bound (or beyond it), or more than half way there.
NEAR = 2.0
# Δχ² of a one-sided 95 % confidence limit: 1.645².
LIMIT_CHI2 = 1.645**2
# A held value is let go when the cost falls into the valid range, to an optimum over RELEASE
# of its standard errors inside, and over PRECISION of its width (float32 resolves no nearer):
# nearer, the images do not tell it from the bound.
RELEASE, PRECISION = 2.0, 1e-5
ROUNDS = 3  # hold-and-solve rounds at most


def unknown_bounds(parameters: tuple[Parameter, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each unknown: its value's low and high bounds (±inf where it has none: positions,
    directions, and the stepwise values, which a search places), and the width by which
    `decode_holding` moves a held value per unit of z."""
    low, high, width = [], [], []
    for p in parameters:
        size, t = p.transform.size, p.transform
        bounded = t.bounds is not None and not p.stepwise
        low += [t.bounds[0] if bounded else -np.inf] * size
        high += [t.bounds[1] if bounded else np.inf] * size
        width += [t.width] * size
    return np.array(low), np.array(high), np.array(width)


def value_rows(parameters: tuple[Parameter, ...]) -> np.ndarray:
    """For each unknown of a bounded transform (one unknown per value component), the row of its
    value in the values' flat vector (the rows of D); -1 for the others."""
    rows, value = [], 0
    for p in parameters:
        size = p.transform.size
        components = int(np.prod(p.transform.value_shape))
        rows += list(range(value, value + size)) if components == size else [-1] * size
        value += components
    return np.array(rows)


def near_bounds(parameters, hold: np.ndarray, r, J, D, values, cov) -> np.ndarray:
    """`hold` with the unknowns added whose values the Gauss–Newton step δ = −J⁺r, mapped to
    the values' units (D·δ), would bring beyond a bound, within NEAR standard errors of it (from
    the unknowns' covariance `cov`, infinite for the values the images do not determine, which
    are not held), or more than half way to it: −1 at the low bound, +1 at the high."""
    low, high, _ = unknown_bounds(parameters)
    rows = value_rows(parameters)
    free = hold == 0
    step = -np.linalg.lstsq(J * free, r, rcond=None)[0]
    hold = hold.copy()
    for i in np.flatnonzero(free & (rows >= 0)):
        if not np.all(np.isfinite(cov[i])):  # undetermined: nothing to hold
            continue
        row = rows[i]
        v, dv = values[row], D[row] @ step
        sigma = abs(D[row, i]) * np.sqrt(max(cov[i, i], 0.0))  # a bounded value depends on its own unknown
        for side, bound in ((-1, low[i]), (1, high[i])):
            if not np.isfinite(bound):
                continue
            now, after = abs(v - bound), (v + dv - bound) * -side  # distance inside, after the step
            if after < max(NEAR * sigma, now / 2):
                hold[i] = side
    return hold


def kkt(hold: np.ndarray, r: np.ndarray, J: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each held unknown h (value = bound + width·z_h, here at z_h = 0): the cost's slope a
    and curvature S into the valid range with the free unknowns fitted again (J's free columns
    projected out), a = s·j⊥·r and S = j⊥·j⊥, s the direction into the range. Returns which to
    let go (the Gauss–Newton step −a/S goes into the range by over RELEASE of its standard errors,
    from the unknowns' covariance `cov`, and by over PRECISION in z), a and S."""
    release, slope, curvature = np.zeros(len(hold), bool), np.zeros(len(hold)), np.zeros(len(hold))
    if not np.any(hold):
        return release, slope, curvature
    free = np.flatnonzero(hold == 0)
    projector = np.linalg.pinv(J[:, free]) if len(free) else np.zeros((0, len(r)))
    r_perp = r - J[:, free] @ (projector @ r)
    for h in np.flatnonzero(hold != 0):
        j = J[:, h] - J[:, free] @ (projector @ J[:, h])
        s = -hold[h]
        slope[h], curvature[h] = s * (j @ r_perp), j @ j
        if curvature[h] > 0:
            step = -slope[h] / curvature[h]
            release[h] = step > max(RELEASE * np.sqrt(cov[h, h]), PRECISION)
    return release, slope, curvature


def one_sided_limit(slope: float, curvature: float, stderr: float) -> float:
    """How far into the valid range (in the unknown's units) the profiled cost a·t + ½S·t² rises
    by ½·LIMIT_CHI2 of the noise along it, σ²·S (σ the value's standard error as if it were
    free, in the same units): the one-sided 95 % confidence limit's distance from the bound."""
    if curvature <= 0:
        return np.inf
    a = max(slope, 0.0)
    return float((-a + np.sqrt(a * a + LIMIT_CHI2 * curvature**2 * stderr**2)) / curvature)


def _owners(parameters) -> list[tuple[Parameter, int, int]]:
    """For each unknown: its parameter, where that parameter's unknowns start, and its component."""
    owners, offset = [], 0
    for p in parameters:
        owners += [(p, offset, k) for k in range(p.transform.size)]
        offset += p.transform.size
    return owners


def next_hold(parameters, hold: np.ndarray, z: np.ndarray, r, J, D, values, cov) -> tuple[np.ndarray, np.ndarray]:
    """One round of the active set at a solve's solution z (r, J, D, the flat `values` and the
    unknowns' covariance there, J with the held unknowns' one-sided columns): the held values
    the KKT test lets go, moved a
    Gauss–Newton step into the range, and the free ones now near a bound held, at z = 0.
    Returns the new hold and the z to solve from."""
    low, high, width = unknown_bounds(parameters)
    release, slope, curvature = kkt(hold, r, J, cov)
    new = near_bounds(parameters, np.where(release, 0, hold), r, J, D, values, cov)
    new[release] = 0
    z = np.where(new != 0, 0.0, z)
    owners, rows = _owners(parameters), value_rows(parameters)
    for h in np.flatnonzero(release):
        p, offset, k = owners[h]
        side = -hold[h]
        value = (low[h] if side > 0 else high[h]) + side * width[h] * (-slope[h] / curvature[h])
        size = p.transform.size
        current = np.array(values[rows[offset] : rows[offset] + size], dtype=np.float64)
        current[k] = value
        z[offset + k] = p.transform.inverse(current.reshape(p.transform.value_shape))[k]
    return new, z


def held_limits(parameters, hold: np.ndarray, r, J, cov, stderr: dict) -> dict[str, np.ndarray]:
    """For each path with a value held at a bound: its one-sided 95 % confidence limits (an
    upper limit for a value held at its low bound, a lower one at its high bound), NaN at the
    components that are free; and `stderr` NaN at the held components, which have no symmetric
    error. `stderr` holds each value's standard error as if it were free."""
    low, high, width = unknown_bounds(parameters)
    _, slope, curvature = kkt(hold, r, J, cov)
    limits = {}
    for h, (p, _, k) in enumerate(_owners(parameters)):
        if hold[h] == 0:
            continue
        side = -hold[h]
        shape = np.shape(stderr[p.path])
        errors = np.array(stderr[p.path], dtype=np.float64).reshape(-1)
        distance = width[h] * one_sided_limit(slope[h], curvature[h], errors[k] / width[h])
        limit = limits.setdefault(p.path, np.full(errors.shape, np.nan))
        limit[k] = np.clip((low[h] if side > 0 else high[h]) + side * distance, low[h], high[h])
        errors[k] = np.nan
        stderr[p.path] = errors.reshape(shape)
    return {path: limit.reshape(np.shape(stderr[path])) for path, limit in limits.items()}
