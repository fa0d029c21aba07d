"""A target image as a fit and explain compare with it: read from its file or array, decoded
from its encoding (linear or sRGB), the pixels its mask picks, and the model of its 8-bit
rounding (the step of one 8-bit value in the compared units, and how the rounding errors of
two residuals move together: by how near their values lie modulo a step)."""

import dataclasses
import pathlib
import warnings

import numpy as np

from ._errors import ArgumentError, LossyTargetWarning, SceneError, TargetEncodingWarning
from ._io import lossless_header, read_image
from ._lossy import looks_compressed
from ._scene import Scene

ENCODINGS = ("linear", "srgb")


def check_encoding(encoding) -> None:
    if encoding not in ENCODINGS:
        raise ArgumentError("encoding", "", f"must be one of {', '.join(ENCODINGS)}; got {encoding!r}")


QUANTUM = 1.0 / 255.0


def decoded(encoded: np.ndarray, encoding: str) -> np.ndarray:
    """What the model is compared with: the file's values as they are ("linear"), or through
    the sRGB curve's inverse, c/12.92 up to 0.04045 and ((c + 0.055)/1.055)^2.4 above."""
    if encoding == "linear":
        return encoded
    knee = np.maximum(encoded, 0.04045)
    return np.where(encoded <= 0.04045, encoded / 12.92, ((knee + 0.055) / 1.055) ** 2.4).astype(encoded.dtype)


def encoded(linear: np.ndarray, encoding: str) -> np.ndarray:
    """`decoded`'s inverse: what a file holds for the compared values `linear`."""
    if encoding == "linear":
        return linear
    knee = np.maximum(linear, 0.0031308)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * knee ** (1 / 2.4) - 0.055)


def decoded_slope(encoded: np.ndarray, encoding: str) -> np.ndarray:
    """d(decoded)/d(encoded) at `encoded`: how far one step of the file's values moves the
    compared value."""
    if encoding == "linear":
        return np.ones_like(encoded)
    knee = np.maximum(encoded, 0.04045)
    return np.where(encoded <= 0.04045, 1 / 12.92, 2.4 / 1.055 * ((knee + 0.055) / 1.055) ** 1.4)


def rounding_variance(encoded: np.ndarray, encoding: str) -> np.ndarray:
    """The variance 8-bit rounding of the file's values adds to each compared value:
    (QUANTUM·d(decoded)/d(encoded))²/12, QUANTUM²/12 everywhere for a linear file."""
    return (QUANTUM * decoded_slope(encoded, encoding)) ** 2 / 12


def load_target(target, scene: Scene, encoding: str = "linear", lossy: bool = False) -> tuple[np.ndarray, bool]:
    """(H, W, 3) float target, decoded from `encoding`, and whether it is 8-bit. A file's faults
    are a SceneError naming the file; an array's an ArgumentError naming `target`."""
    image, eight_bit = read_target(target, scene, encoding, lossy)
    return decoded(image[..., :3], encoding), eight_bit


def read_target(target, scene: Scene, encoding: str, lossy: bool = False) -> tuple[np.ndarray, bool]:
    """(H, W, 3|4) float target as its file or array holds it (alpha kept), and whether it is
    8-bit (a JPEG is not: its error is not rounding). A lossy file is refused, but a JPEG when
    `lossy`; an 8-bit target that shows JPEG's block structure is read with a warning that
    says so, unless `lossy`; a file whose metadata declares an encoding other than `encoding` is
    read as `encoding` all the same, with a warning that says so (not for a JPEG, which declares
    sRGB to OpenImageIO whatever it holds)."""
    is_file = isinstance(target, (str, pathlib.Path))

    def fail(message: str):
        raise SceneError(str(target), "", message) if is_file else ArgumentError("target", "", message)

    check_encoding(encoding)
    if is_file:
        header = lossless_header(target, lossy)
        declared = header.declared if header.format != "jpeg" else None
        if declared is not None and declared != encoding:
            warnings.warn(
                f"{target}: its metadata declares {declared} values; read as {encoding}, the target encoding asked for",
                TargetEncodingWarning,
                stacklevel=3,
            )
        image = read_image(target)
    else:
        try:
            image = np.asarray(target)
            if image.dtype in (np.uint8, np.uint16):  # k/255 or k/65535, as an image file's are read
                image = image / np.float32(np.iinfo(image.dtype).max)
            elif not np.issubdtype(image.dtype, np.floating):
                raise TypeError
            image = image.astype(np.float32)
        except (TypeError, ValueError):
            got = type(target).__name__ + (f" of {target.dtype}" if hasattr(target, "dtype") else "")
            fail(f"must be an image file or an (H, W, 3|4) array of floats, uint8 or uint16; got {got}")
    # 8-bit: every value k/255 (a 16-bit PNG's are not); of files, only PNGs are taken as 8-bit
    on_grid = bool(np.all(np.abs(image * 255 - np.round(image * 255)) < 1e-4))
    eight_bit = on_grid and (not is_file or header.format == "png")
    shape = (scene.camera.height, scene.camera.width)
    if image.ndim != 3 or image.shape[:2] != shape or image.shape[2] not in (3, 4):
        fail(f"is {image.shape}; the scene renders ({shape[0]}, {shape[1]}, 3 or 4)")
    if not np.all(np.isfinite(image)):
        fail("has NaN or infinite pixels")
    if eight_bit and not lossy and looks_compressed(image):
        warnings.warn(
            f"{target if is_file else 'the target array'} shows JPEG's 8x8 block structure: if it was a JPEG, its "
            "compression error is not 8-bit rounding and the errors would be overconfident; fit it with lossy=True "
            "(phongfit fit --lossy, with the JPEG file)",
            LossyTargetWarning,
            stacklevel=3,
        )
    return image, eight_bit


def load_mask(mask, target, image: np.ndarray) -> np.ndarray:
    """The (H·W,) pixels `mask` picks in a view whose target `image` (as read, alpha kept) is
    `target`: an (H, W) array of booleans, an image file (non-zero in any channel: fitted), or
    "alpha" (the target's own alpha channel, non-zero: fitted)."""
    shape = image.shape[:2]
    if isinstance(mask, str) and mask == "alpha":
        if image.shape[2] != 4:
            name = target if isinstance(target, (str, pathlib.Path)) else "the target array"
            raise ArgumentError("mask", "alpha", f"{name} has no alpha channel")
        return image[..., 3].reshape(-1) != 0
    if isinstance(mask, (str, pathlib.Path)):
        pixels = read_image(mask)
        if pixels.shape[:2] != shape:
            raise SceneError(
                str(mask), "", f"is {pixels.shape[1]}x{pixels.shape[0]}; its target is {shape[1]}x{shape[0]}"
            )
        return np.any(pixels != 0, axis=-1).reshape(-1)
    mask = np.asarray(mask, bool)
    if mask.size != shape[0] * shape[1]:
        raise ArgumentError("mask", "", f"is {mask.shape}; its target is ({shape[0]}, {shape[1]})")
    return mask.reshape(-1)


@dataclasses.dataclass(frozen=True)
class Rounding:
    """Where a fit's targets round, which is in the values their files hold: each view's fitted
    target colours as held (P, 3), before any decoding, and each residual's step of 1/255 there
    in the compared units, QUANTUM·d(decoded)/d(held), flat in the residuals' order."""

    held: tuple[np.ndarray, ...]
    step: np.ndarray

    def model(self, r: np.ndarray, variance: float) -> tuple[float, tuple[np.ndarray, np.ndarray, float]]:
        """The rounding model at residuals r (model − target) whose variance is `variance` (σ̂²):
        the variance of the noise beyond the rounding's own (`rounding_errors`), and the rounding
        as `rounding_covariance` takes it (phases, steps, the noise in steps)."""
        held = np.concatenate([np.ravel(h) for h in self.held])
        return rounding_errors(held, self.step, r, variance)


def rounding_errors(
    held: np.ndarray, step: np.ndarray, r: np.ndarray, variance: float
) -> tuple[float, tuple[np.ndarray, np.ndarray, float]]:
    """For 8-bit targets `held` (flat, in [0, 1], as the files hold them) with steps `step` in
    the compared units, and residuals r = model − target of variance σ̂² (`variance`): the
    variance of the noise added before the rounding, σ̂² − mean(q²)/12 (at least 0: the rest of
    σ̂² is the rounding's own), and the rounding as `rounding_covariance` takes it: each
    residual's phase (the model's value there in steps of the held values, 255·held + r/q), its
    step q, and the noise's standard deviation in steps. A residual of step 0 is left out."""
    counted = step > 0
    mean = float(np.mean(step[counted] ** 2)) if np.any(counted) else 0.0
    noise = max(variance - mean / 12, 0.0)
    phase = 255 * held + np.divide(r, step, out=np.zeros_like(r), where=counted)
    return noise, (phase, step, float(np.sqrt(noise / mean)) if mean > 0 else 0.0)


TERMS = 64  # of the rounding covariance's Fourier series: the ones left out weigh under 1% of it


def rounding_covariance(
    weights: np.ndarray, phase: np.ndarray, step: np.ndarray, noise: float, terms: int = TERMS
) -> np.ndarray:
    """Cov(W·e) (N, N) for weights W (N, M) and the 8-bit rounding errors e (M,) of residuals
    whose values are `phase` in steps (`rounding_errors`) of size `step` (q, in the compared
    units), Gaussian noise of `noise` steps added before the rounding.

    A residual's rounding error is q·s(φ), s(x) = round(x) − x, φ its value in steps: a function
    of the true value, not noise. What is not known is where the truth lies within a step, so
    the values are taken as the fitted ones plus one offset u over the whole target, uniform
    over a step. Over u, Var e = q²/12, and two residuals' errors have the covariance

        q_i·q_j·Σ_{k≥1} cos(2πk(φ_i − φ_j))·exp(−4π²k²σ²)/(2π²k²)

    (σ the noise in steps, which draws each residual's value apart before the rounding): 1/12
    of q_i·q_j for equal values, −1/24 for values half a step apart, 0 on average over a step.
    So residuals of one value round alike wherever they are, and a smooth region whose values
    pass through whole steps averages its rounding out. The series is summed to `terms`."""
    a = weights * step[None, :]
    own = a @ a.T
    cov = own / 12
    turn, wave = np.exp(2j * np.pi * phase), np.ones(len(phase), complex)
    for k in range(1, terms + 1):
        damping = np.exp(-4 * np.pi**2 * k**2 * noise**2)
        if damping < 1e-12:
            break
        wave = wave * turn
        c, s = a @ wave.real, a @ wave.imag  # the real and imaginary parts of a·exp(2πikφ)
        cov = cov + damping / (2 * np.pi**2 * k**2) * (np.outer(c, c) + np.outer(s, s) - own)
    return cov
