"""Safe maths for the evaluator: the double-`where` pattern, so that degenerate inputs give
GL's value where GL defines one and finite values and gradients everywhere, without epsilons
that would change a single result.

Vectors inside the evaluator are `Vector`s: x, y and z as separate arrays (structure of arrays),
never (N, 3) arrays. XLA then sees scalar arithmetic per vertex and fuses the whole lighting
equation into vectorised loops over vertices (one per colour channel: see
_lighting.specular_lobes). With (N, 3) arrays, sums over the last axis and
per-vertex values broadcast across the three components split it on CPU into dozens of
memory-bound passes (XLA does not fuse a square root into a broadcast that would recompute it),
about 4x slower at 1M vertices and 8 lights.
"""

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

Vector = tuple[Array, Array, Array]


def components(v: Float[Array, "*N 3"]) -> Vector:
    return v[..., 0], v[..., 1], v[..., 2]


def dot(a: Vector, b: Vector) -> Float[Array, "*N"]:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def length(v: Vector) -> Float[Array, "*N"]:
    """|v|, with the gradient 0 (not NaN) at v = 0."""
    squared = dot(v, v)
    nonzero = squared > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)


def normalize(v: Vector) -> Vector:
    """v·rsqrt(v·v), as GL normalises; the zero vector stays zero."""
    squared = dot(v, v)
    nonzero = squared > 0
    inverse = jnp.where(nonzero, jnp.reciprocal(jnp.sqrt(jnp.where(nonzero, squared, 1.0))), 0.0)
    return v[0] * inverse, v[1] * inverse, v[2] * inverse


def reciprocal(x: Float[Array, "*N"]) -> Float[Array, "*N"]:
    """1/x, and 0 where x = 0 (an attenuation 1/(k0 + k1·d + k2·d²) with nothing to divide by)."""
    nonzero = x != 0
    return jnp.where(nonzero, 1.0 / jnp.where(nonzero, x, 1.0), 0.0)


def power(x: Float[Array, "*N"], exponent: Float[Array, ""], where: Bool[Array, "*N"]) -> Float[Array, "*N"]:
    """x^exponent where `where` holds (x > 0 there), 0 elsewhere, as exp(exponent·ln x): XLA's
    pow on CPU is a scalar library call per element, 3x slower than its vectorised exp and log
    (Mesa's llvmpipe likewise computes pow as exp2(y·log2 x))."""
    return jnp.where(where, jnp.exp(exponent * jnp.log(jnp.where(where, x, 1.0))), 0.0)


@jax.custom_jvp
def clamp_rounding(x: Float[Array, "*N"]) -> Float[Array, "*N"]:
    """clip(x, 0, 1) for an x in [0, 1] but for rounding (a convex combination of clamped
    colours), with the derivative of the exact value, 1: a JVP or VJP then needs no mask from
    the primal x, which for an image's interpolated colours is a second pass over its pixels."""
    return jnp.clip(x, 0.0, 1.0)


@clamp_rounding.defjvp
def _clamp_rounding_jvp(primals, tangents):
    return clamp_rounding(primals[0]), tangents[0]
