"""Lights: GL_LIGHT0..GL_LIGHT7, their transform to eye space, and what each kind delivers."""

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _safe

LightKind = Literal["directional", "point", "spot"]
Frame = Literal["eye", "world"]


def light_kind(position_w: float, spot_cutoff: float) -> LightKind:
    """w = 0 makes a directional light, which GL neither attenuates nor spotlights; a positional
    light is a spot when its cutoff is not 180."""
    if position_w == 0:
        return "directional"
    return "point" if spot_cutoff == 180 else "spot"


class Light(eqx.Module):
    """The state glLightfv sets on one light, as the scene file gives it.

    `position` and `spot_direction` are in the light's own frame: `model_matrix` (a lamp carried
    by an object) and then, for `frame = "world"`, the viewing matrix take them to eye space, as
    the modelview current when GL_POSITION and GL_SPOT_DIRECTION are set does. `kind` is fixed
    when the light is made, from w and the cutoff.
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
    kind: LightKind = eqx.field(static=True)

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

    def incidence(self, vertex: Float[Array, "N 3"]) -> tuple[Float[Array, "N 3"], Float[Array, "N"]]:
        """For an eye-space light: the unit vector L from each vertex towards the light, and the
        factor att·spot that scales the light's ambient, diffuse and specular terms."""
        if self.kind == "directional":
            direction = _safe.normalize(self.position[:3])
            return jnp.broadcast_to(direction, vertex.shape), jnp.ones(vertex.shape[:-1], vertex.dtype)
        to_light = self.position[:3] / self.position[3] - vertex
        distance = _safe.length(to_light)
        direction = _safe.normalize(to_light)
        factor = attenuation(self, distance)
        if self.kind == "spot":
            factor = factor * spot_factor(self, direction)
        return direction, factor


def attenuation(light: Light, distance: Float[Array, "N"]) -> Float[Array, "N"]:
    """att = 1 / (k0 + k1·d + k2·d²) for a positional light."""
    return _safe.reciprocal(
        light.constant_attenuation
        + light.linear_attenuation * distance
        + light.quadratic_attenuation * distance * distance
    )


def spot_factor(light: Light, direction: Float[Array, "N 3"]) -> Float[Array, "N"]:
    """spot = s^exponent with s = (−L)·ŝ, where s > max(cos(cutoff), 0) (Mesa's test is
    strict), else 0."""
    s = _safe.dot(-direction, _safe.normalize(light.spot_direction))
    cos_cutoff = jnp.maximum(jnp.cos(jnp.radians(light.spot_cutoff)), 0.0)
    return _safe.power(s, light.spot_exponent, s > cos_cutoff)


def default_light_colours(index: int) -> dict[str, np.ndarray]:
    """Table 2.10: GL_LIGHT0 is white, lights 1–7 black; all have a black ambient."""
    bright = np.array([1.0, 1.0, 1.0, 1.0]) if index == 0 else np.array([0.0, 0.0, 0.0, 1.0])
    return {"ambient": np.array([0.0, 0.0, 0.0, 1.0]), "diffuse": bright, "specular": bright}
