"""Image files through OpenImageIO, with its error state checked on every call (it fails
quietly otherwise), and writes that never leave half a file behind."""

import os
import pathlib
import tempfile

import numpy as np
from jaxtyping import Float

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


def _replace_atomically(path: pathlib.Path, force: bool, write) -> pathlib.Path:
    """Run `write(temporary_path)` on a file beside `path`, then rename it into place: a reader
    sees the old file or the new one, never half of one. An existing file is kept unless
    `force`."""
    if path.exists() and not force:
        raise FileExistsError(f"{path}: exists; pass --force (force=True) to replace it")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: the folder {path.parent} does not exist")
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent or ".")
    os.close(descriptor)
    try:
        write(temporary)
        os.chmod(temporary, _mode_for(path))
        os.replace(temporary, path)
    except BaseException:
        pathlib.Path(temporary).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, force: bool = False) -> pathlib.Path:
    return _replace_atomically(pathlib.Path(path), force, lambda t: pathlib.Path(t).write_text(text, encoding="utf-8"))


def write_image(path: str | os.PathLike, image: Float[np.ndarray, "H W C"], force: bool = False) -> pathlib.Path:
    """Write an (H, W, 3|4) image in [0, 1]: .png as 8-bit round(255·c); .exr, .tif and .hdr as
    float. The file is written beside its destination and renamed into place, so a reader
    sees the old file or the new one, never half of one. An existing file is kept unless
    `force`."""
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
        ok = output.open(temporary, spec)
        ok = ok and output.write_image(pixels)
        ok = output.close() and ok
        if not ok or output.has_error:
            raise OSError(_one_line(output.geterror() or oiio.geterror()))

    return _replace_atomically(path, force, write)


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


def read_image(path: str | os.PathLike) -> Float[np.ndarray, "H W C"]:
    """An image file as float32 (H, W, C): 8-bit files as k/255, float files as stored. Its
    size is checked against PHONGFIT_MAX_PIXELS before its pixels are read."""
    import OpenImageIO as oiio

    name = str(path)
    image_input = oiio.ImageInput.open(name)
    if image_input is None:
        raise SceneError(name, "", f"cannot read the image ({_one_line(oiio.geterror()) or 'unknown error'})")
    try:
        spec = image_input.spec()
        if message := over(spec.width * spec.height, "pixels", "PHONGFIT_MAX_PIXELS"):
            raise SceneError(name, "", f"{spec.width}x{spec.height} is {message}")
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
