"""JPEG targets: how a file was compressed (its quantisation tables and chroma subsampling, read
by Pillow, or estimated from decoded pixels), an image compressed again as it was, and the test
that an 8-bit image shows JPEG's 8×8 block structure.

JPEG's error is not rounding. Each 8×8 block (16×16 where the chroma is subsampled 2×2) is
transformed and its coefficients rounded to steps of the quantisation table, so the error moves
together over a block; and the chroma, averaged over 2×2 pixels, bleeds across every colour
edge, which biases the values a fit takes from the pixels along an object's outline."""

import dataclasses
import io
import os

import numpy as np

# Pillow's subsampling codes: the pixels of one MCU (rows, columns), whose blocks are compressed together
MCU = {0: (8, 8), 1: (8, 16), 2: (16, 16)}
# the block structure's test: JPEG qualities the image is compressed again at, on its own grid and
# on one shifted half a block; a JPEG's own grid loses several times less
GHOST_QUALITIES = (50, 75, 90, 95)
GHOST_RATIO = 0.3
GHOST_SIDE = 256  # the test looks at the image's top-left corner, up to this many pixels a side


@dataclasses.dataclass(frozen=True)
class Compression:
    """How a JPEG was compressed: its quantisation tables (Pillow's `quantization`, table index →
    64 steps) and its chroma subsampling (Pillow's code: 0 4:4:4, 1 4:2:2, 2 4:2:0)."""

    tables: dict[int, list[int]]
    subsampling: int

    @property
    def mcu(self) -> tuple[int, int]:
        return MCU.get(self.subsampling, MCU[2])

    def compress(self, pixels: np.ndarray, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
        """(H, W, 3) uint8 `pixels` compressed so and decoded, JPEG's block grid starting `offset`
        (rows, columns) pixels above and left of the image (its edge repeated there)."""
        dy, dx = offset
        padded = np.pad(pixels, ((dy, 0), (dx, 0), (0, 0)), mode="edge")
        settings = {"qtables": self.tables} | ({"subsampling": self.subsampling} if self.subsampling in MCU else {})
        return _jpeg(padded, **settings)[dy:, dx:]

    def offsets(self) -> list[tuple[int, int]]:
        """The block-grid offsets a compression is tried at: a 4×4 lattice over one MCU."""
        rows, columns = self.mcu
        return [(dy, dx) for dy in range(0, rows, rows // 4) for dx in range(0, columns, columns // 4)]


def compression_of(path: str | os.PathLike) -> Compression | None:
    """The `Compression` of a JPEG file, as its header says; None for a file of another format."""
    from PIL import Image, JpegImagePlugin

    with Image.open(path) as image:
        tables = getattr(image, "quantization", None)
        if not tables:
            return None
        return Compression({k: list(v) for k, v in tables.items()}, JpegImagePlugin.get_sampling(image))


def estimated_compression(image: np.ndarray) -> Compression:
    """The `Compression` of an 8-bit (H, W, 3|4) image in [0, 1] decoded from a JPEG whose file is
    not at hand: libjpeg's tables of the quality (10 to 100), and the chroma subsampling, whose
    compression on the image's own grid changes it least against on a grid shifted half an MCU
    (a JPEG's coefficients already lie on its own steps). Exact for what libjpeg saved (Pillow,
    OpenImageIO, most software); the nearest such tables for a camera's own."""
    from PIL import Image

    pixels = np.round(255 * np.clip(image[:GHOST_SIDE, :GHOST_SIDE, :3], 0, 1)).astype(np.uint8)

    def ratio(measure, shift: int, **settings) -> float:
        change = lambda x: float(np.mean((measure(_jpeg(x, **settings)) - measure(x)) ** 2)) + 1e-3
        return change(pixels) / change(pixels[shift:, shift:])

    quality = min(range(10, 101), key=lambda q: ratio(_luma, 4, quality=q))
    rgb = lambda x: x.astype(np.float64)
    subsampling = min(MCU, key=lambda code: ratio(rgb, 8, quality=quality, subsampling=code))
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, "JPEG", quality=quality)
    with Image.open(buffer) as saved:
        return Compression({k: list(v) for k, v in saved.quantization.items()}, subsampling)


def _jpeg(pixels: np.ndarray, **settings) -> np.ndarray:
    """(H, W, 3) uint8 `pixels` through Pillow's JPEG encoder with `settings`, and decoded."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buffer, "JPEG", **settings)
    with Image.open(buffer) as decoded:
        return np.asarray(decoded.convert("RGB"))


def _luma(pixels: np.ndarray) -> np.ndarray:
    return pixels[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def looks_compressed(image: np.ndarray) -> bool:
    """Whether an (H, W, 3|4) 8-bit image in [0, 1] shows JPEG's block structure on the grid from
    its top-left corner: compressed again at one of GHOST_QUALITIES, on that grid its luma
    changes under GHOST_RATIO as much as on a grid shifted half a block (a JPEG's coefficients
    already lie on that quality's steps; an image JPEG never touched changes as much either way).
    Images under 32 pixels a side are not tested."""
    pixels = np.round(255 * np.clip(image[:GHOST_SIDE, :GHOST_SIDE, :3], 0, 1)).astype(np.uint8)
    if min(pixels.shape[:2]) < 32:
        return False
    shifted = pixels[4:, 4:]

    def change(x: np.ndarray, quality: int) -> float:
        return float(np.mean((_luma(_jpeg(x, quality=quality)) - _luma(x)) ** 2)) + 1e-3

    return any(change(pixels, q) < GHOST_RATIO * change(shifted, q) for q in GHOST_QUALITIES)
