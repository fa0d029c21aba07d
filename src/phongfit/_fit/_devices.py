"""Fits laid out on several JAX devices: one fit's pixels, or a batch of fits, split among them."""

import dataclasses
import functools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import ArgumentError
from ._problem import Problem


def sharding(devices, split: bool = True):
    """Arrays split along their first axis among `devices` (a list of JAX devices, or "all"), or
    (`split` false) a copy on each: a one-axis `Mesh` and a `NamedSharding` on it."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(jax.devices() if devices == "all" else list(devices)), ("devices",))
    return NamedSharding(mesh, PartitionSpec("devices") if split else PartitionSpec())


def shard_pixels(problem: Problem, devices) -> Problem:
    """The problem with every view's fitted pixels split evenly among `devices` (padded with
    weight-0 pixels to a multiple of their count) and the rest of it replicated: XLA then
    partitions the renders, the residuals and the Jacobian by pixel."""
    split, whole = sharding(devices), sharding(devices, split=False)
    count = split.mesh.devices.size
    problem = problem.padded([-(-len(p) // count) * count for p in problem.pixels])
    put = lambda xs: tuple(jax.device_put(x, split) for x in xs)
    problem = jax.tree_util.tree_map(lambda x: jax.device_put(x, whole) if eqx.is_array(x) else x, problem)
    return dataclasses.replace(
        problem,
        targets=put(problem.targets),
        pixels=put(problem.pixels),
        sources=put(problem.sources),
        weights=put(problem.weights),
    )


def stacked(problems: Sequence[Problem], devices) -> tuple[Problem, int]:
    """The problems as one with a leading batch axis (pixels padded to equal counts, the batch
    to a multiple of the devices' count by repeating the last), split among `devices`."""
    sizes = [max(len(p.pixels[v]) for p in problems) for v in range(len(problems[0].pixels))]
    parts = [eqx.partition(p.padded(sizes), eqx.is_array) for p in problems]
    if any(static != parts[0][1] for _, static in parts):
        raise ArgumentError(
            "scenes",
            "",
            "the scenes differ in structure (objects, lights, image size or free paths); "
            "fit_many needs scenes that differ only in values and geometry",
        )
    count = 1 if devices is None else sharding(devices).mesh.devices.size
    batch = -(-len(parts) // count) * count
    dynamic = [parts[min(k, len(parts) - 1)][0] for k in range(batch)]
    place = jnp.asarray if devices is None else functools.partial(jax.device_put, device=sharding(devices))
    stacked = jax.tree_util.tree_map(lambda *xs: place(np.stack(xs)), *dynamic)
    return eqx.combine(stacked, parts[0][1]), batch
