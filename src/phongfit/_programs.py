"""Traced programs kept on disk, keyed by phongfit's own description of what they compute.

JAX's persistent compilation cache is keyed by the lowered program, so a process that finds a
program there has first traced it: for a fit, tracing optimistix's solver around the render is
most of the time a warm start takes. This store keeps each program as `jax.export` serializes
it, keyed by the structure phongfit compiles it for (`_compile.structure`), the versions
of phongfit's source, JAX and jaxlib, and the devices: a hit skips the tracing, and its
compilation is then found in JAX's persistent cache. It lives in a folder inside that cache's
folder, and is on exactly when that cache is.
"""

import functools
import hashlib
import io
import os
import pathlib
import pickle
import threading
import types
from collections.abc import Callable, Hashable

import equinox as eqx
import jax
import jaxlib
import jaxlib.lapack

from . import _writes


class _Probe(eqx.Module):
    field: int


def _sentinel():
    """The sentinel equinox writes into a Module's tree definition (it tests it by identity),
    read from one Module's definition; None where that definition holds no one object."""
    data = jax.tree_util.tree_structure(_Probe(0)).node_data()[1]
    return data[0] if isinstance(data, tuple) and len(data) == 1 else None


MISSING = _sentinel()

FOLDER = "phongfit-programs"


class _Loads(threading.local):
    """How many programs this thread has loaded from the store."""

    count = 0


LOADS = _Loads()


def folder() -> pathlib.Path | None:
    """Where the programs are kept: inside JAX's compilation cache folder; None when it is off."""
    cache = jax.config.jax_compilation_cache_dir
    return pathlib.Path(cache) / FOLDER if cache else None


def compiled(key: Hashable, function: Callable, args: tuple, compiler_options: dict | None = None) -> Callable:
    """`function` compiled for the call `function(*args)`: from the store where an earlier
    process kept it under `key`, else traced here and kept. Not kept: a key naming a function
    with no importable name (a lambda, a local function), whose description would not tell two
    such functions apart, arguments on several devices, or a program `jax.export` cannot
    serialize (one that calls back to Python)."""
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    path = _path(key, leaves)
    kept = _load(path) if path is not None else None
    if kept is None:
        kept = _export(function, in_tree, leaves) if path is not None else None
        if kept is None:
            return jax.jit(function).lower(*args).compile(compiler_options)
        _keep(path, *kept)
    else:
        LOADS.count += 1
    exported, out_tree = kept
    program = jax.jit(exported.call).lower(*leaves).compile(compiler_options)
    return lambda *a: jax.tree_util.tree_unflatten(out_tree, program(*jax.tree_util.tree_leaves(a)))


def _export(function: Callable, in_tree, leaves) -> tuple[jax.export.Exported, object] | None:
    """`function` exported as a function of its arguments' leaves to its results' leaves (whose
    tree definition is the second item): tree definitions of Modules are not serializable."""
    out_trees = []

    def flat(*leaves):
        results, out_tree = jax.tree_util.tree_flatten(function(*jax.tree_util.tree_unflatten(in_tree, leaves)))
        out_trees.append(out_tree)
        return results

    # jaxlib's LAPACK kernels carry no promise of compatibility across versions: the key holds jaxlib's
    lapack = [jax.export.DisabledSafetyCheck.custom_call(name) for name, *_ in jaxlib.lapack.registrations()["cpu"]]
    try:
        return jax.export.export(jax.jit(flat), disabled_checks=lapack)(*leaves), out_trees[-1]
    except (ValueError, NotImplementedError):
        return None


def _path(key: Hashable, leaves) -> pathlib.Path | None:
    where, text = folder(), _description(key)
    one_device = all(len(x.sharding.device_set) == 1 for x in leaves if isinstance(x, jax.Array))
    if where is None or text is None or not one_device or MISSING is None:
        return None
    text = repr((text, _source_digest(), jax.__version__, jaxlib.__version__, jax.devices()))
    return where / f"{hashlib.blake2b(text.encode(), digest_size=20).hexdigest()}.program"


def _description(key) -> str | None:
    """`key` as text that another process writes the same: its tree definition (with the static
    fields of its Modules) and its leaves, a function by its importable name; None where a
    function has none (a lambda, a local function)."""
    leaves, tree = jax.tree_util.tree_flatten(key)
    named = [f"{x.__module__}.{x.__qualname__}" if isinstance(x, types.FunctionType) else repr(x) for x in leaves]
    text = repr(tree) + repr(named)
    return None if "<lambda>" in text or "<locals>" in text else text


def _load(path: pathlib.Path):
    try:
        with open(path, "rb") as file:
            payload, out_tree = pickle.load(file)
        return jax.export.deserialize(payload), out_tree
    except Exception:  # noqa: BLE001 (absent, from another version, damaged: all mean trace it again)
        return None


def _keep(path: pathlib.Path, exported: jax.export.Exported, out_tree) -> None:
    """Write the program beside its final name and rename it into place, so that a process
    that reads it meanwhile finds the whole of it or none; a folder that cannot be written
    leaves the program unkept."""
    buffer = io.BytesIO()
    _Pickler(buffer).dump((exported.serialize(), out_tree))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = _writes.begin(path)
        try:
            pathlib.Path(temporary).write_bytes(buffer.getvalue())
            _writes.finish(temporary, path, output=False)
        except BaseException:
            _writes.abandon(temporary)
            raise
    except OSError:
        pass


class _Pickler(pickle.Pickler):
    """Pickles an equinox Module's tree definition with its sentinel as the sentinel itself, so
    that the unpickled definition unflattens (equinox tests it by identity)."""

    def reducer_override(self, obj):
        return (_missing, ()) if obj is MISSING else NotImplemented


def _missing():
    return MISSING


@functools.cache
def _source_digest() -> str:
    """A digest of phongfit's Python source: a program traced from other code is not loaded."""
    digest = hashlib.blake2b()
    root = pathlib.Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        digest.update(os.fsencode(path.relative_to(root)) + path.read_bytes())
    return digest.hexdigest()
