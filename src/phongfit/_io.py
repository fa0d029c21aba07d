"""Image files through OpenImageIO, with its error state checked on every call (it fails
quietly otherwise), and writes that never leave half a file behind."""

import dataclasses
import os
import pathlib
import struct

import numpy as np
from jaxtyping import Float

from . import _writes
from ._errors import SceneError
from ._limits import over

# suffix: (OpenImageIO pixel type, channels kept). OpenImageIO itself is imported by the calls
# that read and write, so that importing phongfit does not wait for it.
FORMATS = {
    ".png": ("uint8", 4),
    ".exr": ("float", 4),
    ".tif": ("float", 4),
    ".tiff": ("float", 4),
    ".hdr": ("float", 3),
}


def to_8bit(image: Float[np.ndarray, "H W C"]) -> np.ndarray:
    """What an 8-bit framebuffer stores: round(255·c)."""
    return np.round(255.0 * np.clip(image, 0.0, 1.0)).astype(np.uint8)


def replace_atomically(path: pathlib.Path, force: bool, write) -> pathlib.Path:
    """Run `write(temporary_path)` on a file beside `path`, then rename it into place: a reader
    sees the old file or the new one, never half of one. An existing file is kept unless
    `force`."""
    if path.exists() and not force:
        raise FileExistsError(f"{path}: exists; pass --force (force=True) to replace it")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: the folder {path.parent} does not exist")
    temporary = _writes.begin(path)
    try:
        write(temporary)
        os.chmod(temporary, _mode_for(path))
        _writes.finish(temporary, path)
    except BaseException:
        _writes.abandon(temporary)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, force: bool = False) -> pathlib.Path:
    return replace_atomically(pathlib.Path(path), force, lambda t: pathlib.Path(t).write_text(text, encoding="utf-8"))


def write_image(path: str | os.PathLike, image: Float[np.ndarray, "H W C"], force: bool = False) -> pathlib.Path:
    """Write an (H, W, 3|4) image in [0, 1]: .png as 8-bit round(255·c); .exr, .tif and .hdr as
    float; no file declares a colour encoding (GL's values are written as they are). The file
    is written beside its destination and renamed into place, so a reader sees the old file or
    the new one, never half of one. An existing file is kept unless `force`."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise SceneError(str(path), "", f"cannot write {suffix or 'a file without a suffix'}; use {', '.join(FORMATS)}")
    pixel_type, channels = FORMATS[suffix]
    image = np.asarray(image, dtype=np.float32)[..., :channels]
    pixels = to_8bit(image) if pixel_type == "uint8" else np.ascontiguousarray(image)
    height, width, c = pixels.shape

    def write(temporary: str) -> None:
        import OpenImageIO as oiio

        output = oiio.ImageOutput.create(temporary)
        if output is None:
            raise OSError(_one_line(oiio.geterror()))
        spec = oiio.ImageSpec(width, height, c, pixel_type)
        spec.attribute("DateTime", "")  # no timestamp: the same image gives the same bytes
        spec.attribute("tiff:write_exif", 0)  # (a TIFF's Exif block would want the timestamp)
        if suffix == ".png":  # GL's values as they are, declaring no encoding (OpenImageIO would tag it sRGB)
            spec.attribute("oiio:ColorSpace", "Raw")
        ok = output.open(temporary, spec)
        ok = ok and output.write_image(pixels)
        ok = output.close() and ok
        if not ok or output.has_error:
            raise OSError(_one_line(output.geterror() or oiio.geterror()))

    return replace_atomically(path, force, write)


def _one_line(error: str) -> str:
    """OpenImageIO's error text (often several lines, some repeated) as one line."""
    return "; ".join(dict.fromkeys(line.strip() for line in error.splitlines() if line.strip()))


def _mode_for(path: pathlib.Path) -> int:
    """The replaced file's permissions, or what a plain open() would give a new one (mkstemp
    makes its file private)."""
    if path.exists():
        return path.stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@dataclasses.dataclass(frozen=True)
class ImageHeader:
    """What an image file says of itself before its pixels are read: its size, channel count,
    which channel is alpha (-1: none), OpenImageIO's format name, why its format is lossy
    ("" when it is not), and the encoding its metadata declares ("linear", "srgb", another
    curve in words, or None when it declares none)."""

    width: int
    height: int
    channels: int
    alpha: int
    format: str
    lossy: str
    declared: str | None


# formats, and compressions inside lossless containers, whose error is not rounding
LOSSY_FORMATS = {"jpeg": "JPEG", "webp": "WebP", "jpeg2000": "JPEG 2000", "jpegxl": "JPEG XL", "heif": "HEIF"}
LOSSY_COMPRESSIONS = ("jpeg", "dwaa", "dwab", "b44", "b44a")


def open_image(path: str | os.PathLike):
    """An image file opened by OpenImageIO, its header read (not its pixels) and its size checked
    against PHONGFIT_MAX_PIXELS; the caller closes it."""
    import OpenImageIO as oiio

    name = str(path)
    image_input = oiio.ImageInput.open(name)
    if image_input is None:
        raise SceneError(name, "", f"cannot read the image ({_one_line(oiio.geterror()) or 'unknown error'})")
    spec = image_input.spec()
    if message := over(spec.width * spec.height, "pixels", "PHONGFIT_MAX_PIXELS"):
        image_input.close()
        raise SceneError(name, "", f"{spec.width}x{spec.height} is {message}")
    return image_input


def read_header(path: str | os.PathLike) -> ImageHeader:
    """The `ImageHeader` of an image file, its pixels unread."""
    image_input = open_image(path)
    try:
        spec, name = image_input.spec(), image_input.format_name()
    finally:
        image_input.close()
    compression = str(spec.getattribute("compression") or "").lower()
    lossy = LOSSY_FORMATS.get(name) or (f"{compression} compression" if compression in LOSSY_COMPRESSIONS else "")
    if name == "png":  # OpenImageIO assumes sRGB for every PNG; what the file says is in its chunks
        declared = _png_declared(pathlib.Path(path))
    else:
        declared = _named_encoding(spec.getattribute("oiio:ColorSpace"))
    return ImageHeader(spec.width, spec.height, spec.nchannels, spec.alpha_channel, name, lossy, declared)


def lossless_header(path: str | os.PathLike, lossy: bool = False) -> ImageHeader:
    """`read_header`, refusing a lossy file: its compression error is not the 8-bit rounding a
    fit models, so the errors a fit reports from it would be overconfident. With `lossy`, a JPEG
    is taken (a fit then models its compression: `lossy=True`, `--lossy`)."""
    header = read_header(path)
    if header.lossy and not (lossy and header.format == "jpeg"):
        route = (
            "; or fit the JPEG as it is with lossy=True (phongfit fit --lossy), whose errors include its compression"
            if header.format == "jpeg"
            else ("; lossy=True takes only JPEGs" if lossy else "")
        )
        raise SceneError(
            str(path),
            "",
            f"{header.lossy} is lossy: its compression error is not rounding, and a fit's errors would be "
            f"overconfident; give a lossless original (PNG, EXR or TIFF){route}",
        )
    return header


def _named_encoding(name) -> str | None:
    """ "linear" or "srgb" for an OpenImageIO colour space name that says which, else the name."""
    if not name:
        return None
    lower = str(name).lower()
    if lower.startswith("lin") or "linear" in lower or lower.startswith("aces"):
        return "linear"
    return "srgb" if "srgb" in lower else str(name)


def _png_declared(path: pathlib.Path) -> str | None:
    """The encoding a PNG's chunks before its pixels declare: sRGB, or an ICC profile (iCCP,
    by its name), before gAMA, as the PNG specification ranks them."""
    chunks = {}
    with open(path, "rb") as file:
        file.read(8)
        while len(head := file.read(8)) == 8:
            length, kind = struct.unpack(">I4s", head)
            if kind in (b"IDAT", b"IEND"):
                break
            data = file.read(length)
            file.read(4)  # CRC
            chunks.setdefault(kind, data)
    if b"sRGB" in chunks:
        return "srgb"
    if b"iCCP" in chunks:
        profile = chunks[b"iCCP"].split(b"\0", 1)[0].decode("latin-1")
        named = _named_encoding(profile)
        return named if named in ("linear", "srgb") else f"the ICC profile {profile!r}"
    gamma = struct.unpack(">I", chunks[b"gAMA"])[0] if len(chunks.get(b"gAMA", b"")) == 4 else 0
    if gamma:
        exponent = 100000 / gamma  # the chunk holds 1/γ
        if abs(exponent - 1) < 0.01:
            return "linear"
        return "srgb" if abs(exponent - 2.2) < 0.05 else f"gamma {exponent:.3g}"
    return None


def read_image(path: str | os.PathLike) -> Float[np.ndarray, "H W C"]:
    """An image file as float32 (H, W, C): 8-bit files as k/255, float files as stored. Its
    size is checked against PHONGFIT_MAX_PIXELS before its pixels are read."""
    import OpenImageIO as oiio

    name = str(path)
    image_input = open_image(name)
    try:
        spec = image_input.spec()
        pixels = image_input.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None or image_input.has_error:
            raise SceneError(
                name, "", f"cannot read the image ({_one_line(image_input.geterror() or oiio.geterror())})"
            )
    finally:
        image_input.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    if not np.all(np.isfinite(pixels)):
        raise SceneError(name, "", "the image has NaN or infinite pixels")
    return pixels
