"""Safe maths for the evaluator: the double-`where` pattern, so that degenerate inputs give
GL's value where GL defines one and finite values and gradients everywhere, without epsilons
that would change a single result."""

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float


def dot(a: Float[Array, "*N 3"], b: Float[Array, "*N 3"]) -> Float[Array, "*N"]:
    return jnp.sum(a * b, axis=-1)


def length(v: Float[Array, "*N 3"]) -> Float[Array, "*N"]:
    """|v|, with the gradient 0 (not NaN) at v = 0."""
    squared = dot(v, v)
    nonzero = squared > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)


def normalize(v: Float[Array, "*N 3"]) -> Float[Array, "*N 3"]:
    """v·rsqrt(v·v), as GL normalises; the zero vector stays zero."""
    squared = dot(v, v)
    nonzero = squared > 0
    inverse = jnp.where(nonzero, jnp.reciprocal(jnp.sqrt(jnp.where(nonzero, squared, 1.0))), 0.0)
    return v * inverse[..., None]


def reciprocal(x: Float[Array, "*N"]) -> Float[Array, "*N"]:
    """1/x, and 0 where x = 0 (an attenuation 1/(k0 + k1·d + k2·d²) with nothing to divide by)."""
    nonzero = x != 0
    return jnp.where(nonzero, 1.0 / jnp.where(nonzero, x, 1.0), 0.0)


def power(x: Float[Array, "*N"], exponent: Float[Array, ""], where: Bool[Array, "*N"]) -> Float[Array, "*N"]:
    """x^exponent where `where` holds (x > 0 there), 0 elsewhere."""
    return jnp.where(where, jnp.where(where, x, 1.0) ** exponent, 0.0)
