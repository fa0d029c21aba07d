"""One bounded cache of compiled XLA programs, shared by fit and explain: keyed by a problem's
structure (its static parts, tree structure, shapes, dtypes and shardings), so that a new
target or start re-uses what was compiled for the same structure."""

from collections.abc import Hashable

import equinox as eqx
import jax

from .._cache import LRUCache

KEPT_PROGRAMS = 32  # compiled solves kept; the least recently used is dropped beyond
PROGRAMS = LRUCache(KEPT_PROGRAMS)


def structure(tree) -> tuple[object, Hashable]:
    """(dynamic, key): `tree`'s arrays, and a key of everything else about it that a compiled
    program depends on (its static parts, tree structure, and its arrays' shapes, dtypes and
    shardings)."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    leaves = jax.tree_util.tree_leaves(dynamic)
    layout = tuple((x.shape, x.dtype, getattr(x, "sharding", None)) for x in leaves)
    return dynamic, (static, jax.tree_util.tree_structure(dynamic), layout)
