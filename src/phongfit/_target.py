"""A target image as a fit and explain compare with it: read from its file or array, decoded
from its encoding (linear or sRGB), the pixels its mask picks, and the model of its 8-bit
rounding (the step of one 8-bit value in the compared units, and the regions of equal value
whose rounding errors move together)."""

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


def equal_value_regions(shape: tuple[int, int], pixels: np.ndarray, held: np.ndarray) -> np.ndarray:
    """For each residual (pixel, channel) of one view, in that order, a label of its connected
    region of equal 8-bit value within its channel: 0, 1, … over the three channels together.
    `pixels` (P,) are the residuals' flat pixel indices, `held` (P, 3) their values in [0, 1]."""
    from skimage.measure import label

    height, width = shape
    full = np.full((height * width, 3), -1, np.int64)
    full[pixels] = np.round(255 * held)
    per_channel, first = [], 0
    for c in range(3):
        regions = label(full[:, c].reshape(height, width), background=-1, connectivity=1).reshape(-1)
        per_channel.append(regions[pixels] + first)
        first += int(regions.max()) + 1
    return np.stack(per_channel, axis=1).ravel()
