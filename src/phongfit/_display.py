"""Pictures of images and results: as PNG bytes for a notebook, and as files.

IPython shows an object with a `_repr_png_` method as its picture. Figures are drawn on
matplotlib's `Figure` directly, not through pyplot, so nothing here changes a notebook's
backend."""

import io
import os
import pathlib

import numpy as np

from ._io import replace_atomically, to_8bit

DPI = 90


def png_bytes(image: np.ndarray, compress_level: int = 6) -> bytes:
    """An (H, W, 3|4) image as an 8-bit PNG's bytes: values in [0, 1] as round(255·c), as
    `write_image` writes them; 8-bit values as they are."""
    import PIL.Image

    pixels = np.asarray(image)
    buffer = io.BytesIO()
    PIL.Image.fromarray(pixels if pixels.dtype == np.uint8 else to_8bit(pixels)).save(
        buffer, "PNG", compress_level=compress_level
    )
    return buffer.getvalue()


class Image(np.ndarray):
    """An (H, W, 4) RGBA image in [0, 1], row 0 at the top: a NumPy array in every way, which a
    notebook shows as its picture. Reductions give plain scalars."""

    def __array_wrap__(self, array, context=None, return_scalar=False):
        wrapped = super().__array_wrap__(array, context, return_scalar)
        return wrapped if np.ndim(wrapped) else np.asarray(wrapped)[()]

    def _repr_png_(self) -> bytes | None:
        if self.ndim != 3 or self.shape[-1] not in (3, 4) or not np.issubdtype(self.dtype, np.floating):
            return None  # a slice that is no longer an image: shown as an array
        return png_bytes(self)


def figure_png(figure) -> bytes:
    """A matplotlib `Figure` as PNG bytes."""
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=DPI, format="png")
    return buffer.getvalue()


def write_figure(figure, path: str | os.PathLike, force: bool) -> pathlib.Path:
    """Write a matplotlib `Figure` as a PNG, atomically; an existing file is kept unless `force`."""
    return replace_atomically(pathlib.Path(path), force, lambda t: figure.savefig(t, dpi=DPI, format="png"))
