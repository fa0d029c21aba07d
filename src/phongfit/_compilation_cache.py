"""JAX's persistent compilation cache in the user's cache folder: a fit of a structure that any
earlier process compiled loads its programs from disk rather than compiling them again. The
`phongfit` command turns it on; library users call `enable_compilation_cache`."""

import os
import pathlib
import sys

VARIABLE = "PHONGFIT_CACHE_DIR"
OFF = ("", "0", "off")
# Every program is kept, the small ones too: reading one back takes milliseconds, compiling it
# tens of them (a fit's host code works in NumPy and runs none; other commands run some).
MIN_COMPILE_SECONDS = 0.0


def default_folder() -> pathlib.Path | None:
    """The cache folder: $PHONGFIT_CACHE_DIR (None when it is "off", "0" or empty), else the
    platform's user cache folder's phongfit/jax ($XDG_CACHE_HOME or ~/.cache on Linux)."""
    value = os.environ.get(VARIABLE)
    if value is not None:
        return None if value.strip().lower() in OFF else pathlib.Path(value).expanduser()
    if sys.platform == "win32":
        base = pathlib.Path(os.environ.get("LOCALAPPDATA") or pathlib.Path.home() / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = pathlib.Path.home() / "Library" / "Caches"
    else:
        base = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return base / "phongfit" / "jax"


def enable_compilation_cache(path: "str | os.PathLike | None" = None) -> pathlib.Path | None:
    """Keep the programs phongfit compiles (and every other JAX program of the process) in JAX's
    persistent compilation cache, and phongfit's traced solves in a folder inside it (see
    `_programs`), so that a later process fitting a problem of the same structure loads them
    rather than tracing and compiling them. This sets JAX's global
    `jax_compilation_cache_dir` configuration; the `phongfit` command calls it on start.

    **Arguments:**

    - `path`: the cache folder; by default `$PHONGFIT_CACHE_DIR`, else phongfit/jax in the
        user's cache folder (`$XDG_CACHE_HOME` or ~/.cache on Linux). `PHONGFIT_CACHE_DIR=off`
        (or 0, or empty) leaves the cache off when no `path` is given.

    **Returns:**

    The folder the cache is in, or None when it was left off.
    """
    folder = pathlib.Path(path).expanduser() if path is not None else default_folder()
    if folder is None:
        return None
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    compilation_cache.reset_cache()  # a process that compiled before reads the folder from now on
    return folder
