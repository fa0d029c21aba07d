"""One bounded cache of compiled XLA programs, shared by fit and explain: keyed by a problem's
structure (its static parts, tree structure, shapes, dtypes and shardings), so that a new
target or start re-uses what was compiled for the same structure."""

import functools
import threading
import time
from collections.abc import Callable, Hashable

import equinox as eqx
import jax

from . import _programs
from ._cache import LRUCache

KEPT_PROGRAMS = 32  # compiled solves kept; the least recently used is dropped beyond
PROGRAMS = LRUCache(KEPT_PROGRAMS)


class _Lookups(threading.local):
    """This thread's count of JAX's persistent-cache hits and misses, from its monitoring events."""

    hits = misses = 0


_LOOKUPS = _Lookups()
_EVENTS = {"/jax/compilation_cache/cache_hits": "hits", "/jax/compilation_cache/cache_misses": "misses"}


def _count(event: str, **_) -> None:
    if event in _EVENTS:
        setattr(_LOOKUPS, _EVENTS[event], getattr(_LOOKUPS, _EVENTS[event]) + 1)


@functools.cache
def _listen() -> None:
    """Count this process's persistent-cache lookups from the first announced build on."""
    jax.monitoring.register_event_listener(_count)


def announced(build: Callable[[], object], what: str | None):
    """`build()`, saying before that it compiles `what` and after how long it took, and whether
    the program came from phongfit's store of traced programs (`_programs`) or from JAX's
    persistent compilation cache (every lookup meanwhile a hit); silently when `what` is None."""
    if what is None:
        return build()
    _listen()
    print(f"compiling {what} (first run for this problem's structure)", flush=True)
    hits, misses, loads, start = _LOOKUPS.hits, _LOOKUPS.misses, _programs.LOADS.count, time.perf_counter()
    program = build()
    loaded = _programs.LOADS.count > loads or (_LOOKUPS.hits > hits and _LOOKUPS.misses == misses)
    print(f"  {'loaded from the compilation cache' if loaded else 'compiled'} in {time.perf_counter() - start:.2f} s")
    return program


def structure(tree) -> tuple[object, Hashable]:
    """(dynamic, key): `tree`'s arrays, and a key of everything else about it that a compiled
    program depends on (its static parts, tree structure, and its arrays' shapes, dtypes and
    shardings)."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    leaves = jax.tree_util.tree_leaves(dynamic)
    layout = tuple((x.shape, x.dtype, getattr(x, "sharding", None)) for x in leaves)
    return dynamic, (static, jax.tree_util.tree_structure(dynamic), layout)


def cached(name: str, function: Callable, args: tuple, compiler_options: dict | None = None):
    """`function(*args)` by a program compiled once per structure of `args` (in this process,
    and in the store of `_programs` across processes); `name` tells the functions apart."""
    dynamic, key = structure(args)
    static, key = key[0], (name, key)
    program = PROGRAMS.get(
        key,
        lambda: _programs.compiled(key, lambda *d: function(*eqx.combine(d, static)), dynamic, compiler_options),
    )
    return program(*dynamic)
