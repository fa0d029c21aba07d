"""A JPEG target's compression error, as a share of a fit's covariance.

The error is deterministic but not rounding: coefficients rounded to the quantisation table's
steps in each block (errors that move together over the block), and the chroma averaged over
2×2 pixels (a bias along every colour edge, the object's outline first). Its effect on the
values is estimated from the model itself: the fitted render, saved as the target was (8-bit,
through the target's encoding), is compressed again with the target's own tables and
subsampling, with JPEG's block grid at each offset of a lattice over one MCU, and a
Gauss–Newton fit to each of those renders would move the unknowns by δₖ = J⁺·eₖ. The mean of
δₖδₖᵀ (the shift common to every offset, the chroma's bias, and their spread, where each block's
coefficients round) is added to the unknowns' covariance."""

import numpy as np

from .._compile import cached
from .._params import ImageModel
from .._target import decoded, encoded
from ._evaluation import RUN_ONCE
from ._problem import Problem, Setup


def _image(model: ImageModel, values: tuple) -> np.ndarray:
    return model({p.path: v for p, v in zip(model.parameters, values)})


def compression_errors(problem: Problem, compressions, values: dict, encoding: str) -> np.ndarray:
    """(M, K): each residual's change, in the compared units, when each view's fitted render
    (at `values`) is compressed again as its target was (`compressions`, one a view; None: not
    compressed) at each of K block-grid offsets."""
    columns = []
    for model, pixels, compression in zip(problem.models, problem.pixels, compressions):
        own = tuple(np.asarray(values[p.path]) for p in model.parameters)
        image = np.asarray(cached("the fitted render", _image, (model, own), RUN_ONCE), np.float64)[..., :3]
        held = np.round(255 * np.clip(encoded(image, encoding), 0, 1)).astype(np.uint8)
        pixels = np.asarray(pixels)
        before = decoded(held.reshape(-1, 3)[pixels] / 255.0, encoding)
        if compression is None:
            columns.append(np.zeros((before.size, 1)))
            continue
        changes = []
        for offset in compression.offsets():
            after = compression.compress(held, offset).reshape(-1, 3)[pixels] / 255.0
            changes.append((decoded(after, encoding) - before).ravel())
        columns.append(np.stack(changes, axis=1))
    count = max(c.shape[1] for c in columns)
    return np.concatenate([np.broadcast_to(c, (c.shape[0], count)) for c in columns])


def compression_covariance(setup: Setup, values: dict, jacobian: np.ndarray) -> np.ndarray | None:
    """(N, N): the mean of δₖδₖᵀ over the block-grid offsets, δₖ = J⁺·eₖ (see the module), J
    with the stepwise values' columns left out as the covariance leaves them; None where no
    target of `setup` was compressed."""
    if not setup.lossy:
        return None
    problem = setup.problem
    owners = [p for p in problem.parameters for _ in range(p.transform.size)]
    J = jacobian * ~np.array([p.stepwise for p in owners])
    errors = compression_errors(problem, setup.compressions, values, setup.encoding)
    shifts = np.linalg.pinv(J.T @ J, rcond=1e-12, hermitian=True) @ (J.T @ errors)  # as `covariance` inverts
    return shifts @ shifts.T / shifts.shape[1]
