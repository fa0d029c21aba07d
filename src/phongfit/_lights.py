"""A light's own terms for eye-space lights (OpenGL 2.1, section 2.14.1): the unit vector L
towards it, its attenuation and its spotlight factor."""

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from . import _safe
from ._state import Light


def direction(light: Light, vertex: _safe.Vector) -> _safe.Vector:
    """L: P^ for a directional light, (P/w − V)^ for a positional one."""
    if light.directional:
        return tuple(jnp.broadcast_to(c, vertex[0].shape) for c in _safe.normalize(_safe.components(light.position)))
    return _safe.normalize(_to_light(light, vertex))


def attenuation_factor(light: Light, vertex: _safe.Vector) -> Float[Array, " N"]:
    """att at each vertex: 1 for a directional light."""
    if light.directional:
        return jnp.ones_like(vertex[0])
    return attenuation(light, _safe.length(_to_light(light, vertex)))


def spot_factor(light: Light, towards: _safe.Vector) -> Float[Array, " N"]:
    """`spot`, or 1 where the cutoff is 180 (no spot): the cutoff is a value, not a kind."""
    return jnp.where(light.spot_cutoff == 180, 1.0, spot(light, towards))


def attenuated(light: Light) -> Bool[Array, ""]:
    """Whether Mesa's vertex program multiplies the light's terms by an attenuation: for a spot
    (cutoff not 180), and for a positional light whose (k0, k1, k2) is not (1, 0, 0)."""
    spot = light.spot_cutoff != 180
    if light.directional:
        return spot
    k = (light.constant_attenuation, light.linear_attenuation, light.quadratic_attenuation)
    return spot | (k[0] != 1) | (k[1] != 0) | (k[2] != 0)


def attenuation(light: Light, distance: Float[Array, " N"]) -> Float[Array, " N"]:
    """att = 1 / (k0 + k1·d + k2·d²) for a positional light (a directional one has att = 1)."""
    return _safe.reciprocal(
        light.constant_attenuation
        + light.linear_attenuation * distance
        + light.quadratic_attenuation * distance * distance
    )


def spot(light: Light, towards: _safe.Vector) -> Float[Array, " N"]:
    """spot = s^exponent with s = (−L)·ŝ, where s > max(cos(cutoff), 0) (Mesa's test is
    strict), else 0."""
    axis = _safe.normalize(_safe.components(light.spot_direction))
    s = -_safe.dot(towards, axis)
    cos_cutoff = jnp.maximum(jnp.cos(jnp.radians(light.spot_cutoff)), 0.0)
    return _safe.power(s, light.spot_exponent, s > cos_cutoff)


def _to_light(light: Light, vertex: _safe.Vector) -> _safe.Vector:
    return tuple(light.position[k] / light.w - vertex[k] for k in range(3))
