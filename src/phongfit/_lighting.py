"""The lighting equation of OpenGL 2.1 (section 2.14.1) as Mesa evaluates it, per vertex in eye
space (the reference is docs/lighting.md); the notation is the specification's:

    c = e_cm + a_cm·a_cs
        + Σ_i att_i·spot_i·[a_cm·a_cli + (n ⊙ L_i)·d_cm·d_cli + f_i·(n ⊙ h_i)^s_rm·s_cm·s_cli]

with u ⊙ v = max(u·v, 0), every channel clamped to [0, 1], alpha the material's diffuse alpha.
"""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import _lights, _safe
from ._safe import Vector
from ._state import COLOR_MATERIAL_SLOTS, ColorMaterial, Light, Lighting, LightModel, Material


class ShadingPoints(eqx.Module):
    """Where the equation is evaluated: eye-space positions and the normals GL lights with
    (after M^-T and GL_NORMALIZE or GL_RESCALE_NORMAL): an object's vertices, or its pixels.

    `vertices` and `weights`, where given, say which of the mesh's vertices each point's colour
    (glColorPointer's) is interpolated from, and with which weights; without them, point k is
    vertex k."""

    position: Float[Array, "N 3"]
    normal: Float[Array, "N 3"]
    vertices: Int[Array, "N 3"] | None = None
    weights: Float[Array, "N 3"] | None = None

    def __check_init__(self):
        if np.shape(self.position)[-1:] != (3,) or np.shape(self.position) != np.shape(self.normal):
            raise ValueError(
                f"ShadingPoints: position and normal must both have shape (N, 3); got "
                f"{np.shape(self.position)} and {np.shape(self.normal)}"
            )
        if (self.vertices is None) != (self.weights is None):
            raise ValueError("ShadingPoints: give vertices and weights together, or neither")

    def colors(self, vertex_colors: Float[Array, "V 4"]) -> Float[Array, "N 4"]:
        """The vertices' colours at these points."""
        if self.vertices is None:
            return vertex_colors
        return sum(self.weights[:, k, None] * vertex_colors[self.vertices[:, k]] for k in range(3))


def half_vector(direction: Vector, viewer: Vector) -> Vector:
    """h = (L + v)^, v = (0, 0, 1) for an infinite viewer, −V^ for a local one."""
    return _safe.normalize(tuple(d + v for d, v in zip(direction, viewer)))


def reflection(direction: Vector, normal: Vector) -> Vector:
    """r = 2(n·L)n − L: L mirrored about n, for the lecture's (v·r)^α."""
    twice = 2.0 * _safe.dot(normal, direction)
    return tuple(twice * n - d for n, d in zip(normal, direction))


def specular_factor(
    light_model: LightModel,
    light: Light,
    normal: Vector,
    direction: Vector,
    viewer: Vector,
    shininess: Float[Array, ""],
    powerless: Bool[Array, ""],
) -> Float[Array, " N"]:
    """f_i·(n ⊙ h)^s (or f_i·(v ⊙ r)^s), f_i = [n·L > 0], as Mesa's fixed-function vertex
    program computes it. Its LIT instruction gives max(n·h, 0)^s, which is 0 where n·h <= 0 for
    every s, 0 included. When no side's shininess is non-zero (`powerless`), the program has no
    power: the term is f_i, except for a light it attenuates (`_lights.attenuated`), where it
    runs LIT on (n·L, n·L, n·L, n·L) and the term is (n·L)^(n·L)."""
    if light_model.specular == "blinn":
        cosine = _safe.dot(normal, half_vector(direction, viewer))
    else:
        cosine = _safe.dot(viewer, reflection(direction, normal))
    lit_cosine = _safe.dot(normal, direction)
    lit = lit_cosine > 0
    lobe = _safe.power(cosine, shininess, cosine > 0)
    without_power = jnp.where(_lights.attenuated(light), _safe.power(lit_cosine, lit_cosine, lit), 1.0)
    return jnp.where(lit, jnp.where(powerless, without_power, lobe), 0.0)


LOOP_MIN_POINTS = 4096


def specular_lobes(
    light_model: LightModel,
    lights: Sequence[Light],
    material: Material,
    powerless: Bool[Array, ""],
    vertex: Vector,
    normal: Vector,
    viewer: Vector,
) -> list[Float[Array, "2 N"]]:
    """`specular_factor` and the spot factor (`_lights.spot_factor`) of each light. For many
    points, in a loop over the lights (lax.map of a lax.switch on the light) that XLA does not
    fuse into the colour: XLA on CPU writes each channel of the (N, 4) colour in a loop of its
    own, each of which would evaluate every light's half vector, logs and exps again; the loop
    evaluates them once, into a (lights, 2, N) buffer. (XLA runs a switch's branches on all
    cores, a scan's body on one.) For few points the loop's own costs (its compilation, a while
    loop per evaluation, two per VJP) outweigh that."""

    def lobe(light):
        direction = _lights.direction(light, vertex)
        return jnp.stack(
            [
                specular_factor(light_model, light, normal, direction, viewer, material.shininess, powerless),
                _lights.spot_factor(light, direction),
            ]
        )

    lobes = [lambda light=light: lobe(light) for light in lights]
    if not lights or jnp.size(vertex[0]) < LOOP_MIN_POINTS:
        return [lobe() for lobe in lobes]
    return list(jax.lax.map(lambda i: jax.lax.switch(i, lobes), jnp.arange(len(lights))))


def material_colours(
    material: Material, colors: Float[Array, "N 4"] | None, mask: Float[Array, "4"] | None
) -> dict[str, Float[Array, "4 N"]]:
    """The material colours (ambient, diffuse, specular, emission) channel by channel: each the
    material's own as (4, 1), or, with `colors`, (4, N) with the points' colours where `mask` (a
    ColorMaterial's) marks it."""
    own = {name: getattr(material, name)[:, None] for name in COLOR_MATERIAL_SLOTS}
    if colors is None:
        return own
    return {name: jnp.where(mask[k] > 0.5, colors.T, own[name]) for k, name in enumerate(COLOR_MATERIAL_SLOTS)}


def shade_side(
    light_model: LightModel,
    lights: Sequence[Light],
    material: Material,
    points: ShadingPoints,
    powerless: Bool[Array, ""],
    colors: Float[Array, "N 4"] | None = None,
    mask: Float[Array, "4"] | None = None,
) -> Float[Array, "N 4"]:
    """The clamped RGBA colour of one side, for eye-space lights; `powerless` where no side lit
    has a non-zero shininess (see specular_factor); the points' `colors` in place of the
    material colours `mask` marks (see material_colours). Vectors and colours are evaluated
    component by component (see _safe), the specular lobes and spot factors once per light (see
    specular_lobes)."""
    vertex, normal = _safe.components(points.position), _safe.components(points.normal)
    if light_model.local_viewer:
        viewer = tuple(-c for c in _safe.normalize(vertex))
    else:
        viewer = (0.0, 0.0, 1.0)
    m = material_colours(material, colors, mask)
    colour = list(m["emission"][:3] + m["ambient"][:3] * light_model.ambient[:3, None])
    for light, (specular, spot) in zip(
        lights, specular_lobes(light_model, lights, material, powerless, vertex, normal, viewer)
    ):
        direction = _lights.direction(light, vertex)
        factor = _lights.attenuation_factor(light, vertex) * spot
        diffuse = jnp.maximum(_safe.dot(normal, direction), 0.0)
        ambient = m["ambient"][:3] * light.ambient[:3, None]
        diffuse_colour = m["diffuse"][:3] * light.diffuse[:3, None]
        specular_colour = m["specular"][:3] * light.specular[:3, None]
        colour = [
            c + factor * (ambient[k] + diffuse * diffuse_colour[k] + specular * specular_colour[k])
            for k, c in enumerate(colour)
        ]
    rgba = jnp.broadcast_arrays(*colour, m["diffuse"][3], vertex[0])[:4]
    return jnp.clip(jnp.stack(rgba, axis=-1), 0.0, 1.0)


def shade(
    light_model: LightModel,
    lights: Sequence[Light],
    material: Material,
    back_material: Material,
    points: ShadingPoints,
    color_material: ColorMaterial | None = None,
) -> tuple[Float[Array, "N 4"], Float[Array, "N 4"]]:
    """(front, back) colours at `points` lit by eye-space `lights`. With TWO_SIDE the back colour
    is lit with −n and the back material; without it, back faces take the front colour. A
    `color_material` puts the points' vertex colours in place of the material colours it names."""
    colors = front_mask = back_mask = None
    if color_material is not None:
        colors = points.colors(color_material.rgba())
        front_mask, back_mask = color_material.front, color_material.back
    powerless = material.shininess == 0
    if not light_model.two_side:
        front = shade_side(light_model, lights, material, points, powerless, colors, front_mask)
        return front, front
    powerless = powerless & (back_material.shininess == 0)
    flipped = ShadingPoints(points.position, -points.normal)
    front = shade_side(light_model, lights, material, points, powerless, colors, front_mask)
    return front, shade_side(light_model, lights, back_material, flipped, powerless, colors, back_mask)


def shade_objects(
    lighting: Lighting,
    view: Float[Array, "4 4"],
    light_slots: Sequence[tuple[int, ...]],
    points: Sequence[ShadingPoints],
) -> list[tuple[Float[Array, "N 4"], Float[Array, "N 4"]]]:
    """(front, back) colours for each object: `points[k]` lit by the lights in `light_slots[k]`
    (positions in `lighting.lights`) with the object's materials and colour material."""
    eye_lights = [light.in_eye_space(view) for light in lighting.lights]
    return [
        shade(
            lighting.light_model,
            [eye_lights[s] for s in slots],
            lighting.materials[k],
            lighting.back_materials[k],
            object_points,
            lighting.color_material(k),
        )
        for k, (slots, object_points) in enumerate(zip(light_slots, points))
    ]
