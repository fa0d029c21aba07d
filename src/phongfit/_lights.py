"""Lights: GL_LIGHT0..GL_LIGHT7, their transform to eye space, and what each kind delivers."""

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _safe

Frame = Literal["eye", "world"]


class Light(eqx.Module):
    """The state glLightfv sets on one light, as the scene file gives it.

    `position` and `spot_direction` are in the light's own frame: `model_matrix` (a lamp carried
    by an object) and then, for `frame = "world"`, the viewing matrix take them to eye space, as
    the modelview current when GL_POSITION and GL_SPOT_DIRECTION are set does.

    What kind of light it is stays fixed once it is made: `directional` when w = 0 (GL does not
    attenuate it), `spot` when the cutoff is not 180 (GL spotlights directional lights too, with
    L = P^, as Mesa does).
    """

    position: Float[Array, "4"]
    ambient: Float[Array, "4"]
    diffuse: Float[Array, "4"]
    specular: Float[Array, "4"]
    spot_direction: Float[Array, "3"]
    spot_cutoff: Float[Array, ""]
    spot_exponent: Float[Array, ""]
    constant_attenuation: Float[Array, ""]
    linear_attenuation: Float[Array, ""]
    quadratic_attenuation: Float[Array, ""]
    model_matrix: Float[Array, "4 4"]
    index: int = eqx.field(static=True)
    frame: Frame = eqx.field(static=True)
    enabled: bool = eqx.field(static=True)
    directional: bool = eqx.field(static=True)
    spot: bool = eqx.field(static=True)

    @property
    def kind(self) -> str:
        """"directional", "point", "spot" or "directional spot"."""
        words = (["directional"] if self.directional else []) + (["spot"] if self.spot else [])
        return " ".join(words) or "point"

    def in_eye_space(self, view: Float[Array, "4 4"]) -> "Light":
        """The same light with its position and spot direction in eye space:
        P_eye = M·P and s_eye = M₃ₓ₃·s, M = (view if frame is "world" else I) · model_matrix."""
        m = self.model_matrix
        if self.frame == "world":
            m = jnp.asarray(view, dtype=m.dtype) @ m
        return eqx.tree_at(
            lambda light: (light.position, light.spot_direction, light.model_matrix),
            self,
            (m @ self.position, m[:3, :3] @ self.spot_direction, jnp.eye(4, dtype=m.dtype)),
        )

    def incident(self, vertex: _safe.Vector) -> tuple[_safe.Vector, Float[Array, "N"]]:
        """For an eye-space light: the unit vector L from each vertex towards the light, and the
        factor att·spot that scales the light's ambient, diffuse and specular terms (on
        components, see _safe)."""
        direction = self.direction(vertex)
        if self.directional:
            factor = jnp.ones_like(vertex[0])
        else:
            factor = attenuation(self, _safe.length(self._to_light(vertex)))
        if self.spot:
            factor = factor * spot(self, direction)
        return direction, factor

    def direction(self, vertex: _safe.Vector) -> _safe.Vector:
        """L: P^ for a directional light, (P/w − V)^ for a positional one."""
        if self.directional:
            return tuple(jnp.broadcast_to(c, vertex[0].shape) for c in _safe.normalize(_safe.components(self.position[:3])))
        return _safe.normalize(self._to_light(vertex))

    def _to_light(self, vertex: _safe.Vector) -> _safe.Vector:
        return tuple(self.position[k] / self.position[3] - vertex[k] for k in range(3))


def attenuation(light: Light, distance: Float[Array, "N"]) -> Float[Array, "N"]:
    """att = 1 / (k0 + k1·d + k2·d²) for a positional light (a directional one has att = 1)."""
    return _safe.reciprocal(
        light.constant_attenuation
        + light.linear_attenuation * distance
        + light.quadratic_attenuation * distance * distance
    )


def spot(light: Light, direction: _safe.Vector) -> Float[Array, "N"]:
    """spot = s^exponent with s = (−L)·ŝ, where s > max(cos(cutoff), 0) (Mesa's test is
    strict), else 0."""
    axis = _safe.normalize(_safe.components(light.spot_direction))
    s = -_safe.dot(direction, axis)
    cos_cutoff = jnp.maximum(jnp.cos(jnp.radians(light.spot_cutoff)), 0.0)
    return _safe.power(s, light.spot_exponent, s > cos_cutoff)


def default_light_colours(index: int) -> dict[str, np.ndarray]:
    """Table 2.10: GL_LIGHT0 is white, lights 1–7 black; all have a black ambient."""
    bright = np.array([1.0, 1.0, 1.0, 1.0]) if index == 0 else np.array([0.0, 0.0, 0.0, 1.0])
    return {"ambient": np.array([0.0, 0.0, 0.0, 1.0]), "diffuse": bright, "specular": bright}
