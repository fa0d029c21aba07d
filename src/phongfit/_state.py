"""The lighting state: what glLightModel, glLightfv and glMaterialfv set, as `equinox.Module`
pytrees. The scene model builds them and the evaluator is a function of them; this module
imports neither."""

import dataclasses
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

Frame = Literal["eye", "world"]
SpecularModel = Literal["blinn", "phong"]


def _check_shapes(module: eqx.Module, shapes: dict[str, tuple[int, ...]]) -> None:
    """Raise a ValueError naming the first field whose array does not have its shape."""
    for name, shape in shapes.items():
        got = np.shape(getattr(module, name))
        if got != shape:
            raise ValueError(f"{type(module).__name__}.{name}: must have shape {shape}; got {got}")


class LightModel(eqx.Module):
    """glLightModel: GL_LIGHT_MODEL_AMBIENT (a_cs), LOCAL_VIEWER and TWO_SIDE, and which
    specular term to use: GL's half vector ("blinn") or the lecture's mirror vector ("phong")."""

    ambient: Float[Array, "4"]
    local_viewer: bool = eqx.field(static=True)
    two_side: bool = eqx.field(static=True)
    specular: SpecularModel = eqx.field(static=True)

    def __check_init__(self):
        _check_shapes(self, {"ambient": (4,)})


class Light(eqx.Module):
    """The state glLightfv sets on one light, as the scene file gives it.

    `position` and `spot_direction` are in the light's own frame: `model_matrix` (a lamp carried
    by an object) and then, for `frame = "world"`, the viewing matrix take them to eye space, as
    the modelview current when GL_POSITION and GL_SPOT_DIRECTION are set does.

    GL_POSITION is `position`, its xyz (a value), and `w` (static): w is GL's choice of kind, not
    a coordinate, so no gradient moves it. w = 0 makes the light `directional` (towards xyz, not
    attenuated); any other w puts it at the point xyz/w. A new w (`dataclasses.replace`) is a new
    structure, which `jax.jit` traces again. The light is a spot wherever `spot_cutoff` is not
    180, as a value: a cutoff set in the pytree takes effect (GL spotlights directional lights
    too, with L = P^, as Mesa does).
    """

    position: Float[Array, "3"]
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
    w: float = eqx.field(static=True, converter=float)

    def __check_init__(self):
        scalar = ()
        _check_shapes(
            self,
            {
                "position": (3,),
                "ambient": (4,),
                "diffuse": (4,),
                "specular": (4,),
                "spot_direction": (3,),
                "spot_cutoff": scalar,
                "spot_exponent": scalar,
                "constant_attenuation": scalar,
                "linear_attenuation": scalar,
                "quadratic_attenuation": scalar,
                "model_matrix": (4, 4),
            },
        )

    @property
    def directional(self) -> bool:
        """Whether GL_POSITION's w is 0: a light at infinity, in the direction xyz."""
        return self.w == 0

    @property
    def spot(self) -> bool:
        """Whether the cutoff is not 180 (of concrete values: a traced cutoff has no truth value)."""
        return bool(self.spot_cutoff != 180)

    @property
    def homogeneous(self) -> np.ndarray:
        """GL_POSITION as the four numbers glLightfv takes (of concrete values)."""
        return np.append(np.asarray(self.position, np.float64), self.w)

    @property
    def kind(self) -> str:
        """ "directional", "point", "spot" or "directional spot"."""
        words = (["directional"] if self.directional else []) + (["spot"] if self.spot else [])
        return " ".join(words) or "point"

    def in_eye_space(self, view: Float[Array, "4 4"]) -> "Light":
        """The same light with its position and spot direction in eye space: P_eye = M·P and
        s_eye = M₃ₓ₃·s, M = (view if frame is "world" else I) · model_matrix; a positional light's
        P_eye as the point it names (w = 1)."""
        m = self.model_matrix
        if self.frame == "world":
            m = jnp.asarray(view, dtype=m.dtype) @ m
        p = m[:, :3] @ self.position + m[:, 3] * self.w
        return dataclasses.replace(
            self,
            position=p[:3] if self.directional else p[:3] / p[3],
            spot_direction=m[:3, :3] @ self.spot_direction,
            model_matrix=jnp.eye(4, dtype=m.dtype),
            w=self.w if self.directional else 1.0,
        )


class Material(eqx.Module):
    """GL_AMBIENT, GL_DIFFUSE, GL_SPECULAR, GL_EMISSION (RGBA) and GL_SHININESS of one face.

    The lit colour's alpha is the diffuse alpha (OpenGL 2.1, section 2.14.1).
    """

    ambient: Float[Array, "4"]
    diffuse: Float[Array, "4"]
    specular: Float[Array, "4"]
    emission: Float[Array, "4"]
    shininess: Float[Array, ""]

    def __check_init__(self):
        _check_shapes(self, {"ambient": (4,), "diffuse": (4,), "specular": (4,), "emission": (4,), "shininess": ()})


COLOR_MATERIAL_MODES = ("ambient_and_diffuse", "ambient", "diffuse", "specular", "emission")
COLOR_MATERIAL_FACES = ("front_and_back", "front", "back")
COLOR_MATERIAL_SLOTS = ("ambient", "diffuse", "specular", "emission")  # the order of a mask's entries


class ColorMaterial(eqx.Module):
    """glEnable(GL_COLOR_MATERIAL) with glColorMaterial(face, mode) and a colour array
    (glColorPointer): each vertex's colour stands in for the material colours `mode` names, on
    the faces `face` names, in that vertex's equation.

    `colors` is the mesh's (N, 3) or (N, 4) array (RGB takes alpha 1, as glColor3 does).
    `front` and `back` are masks over (ambient, diffuse, specular, emission), 1 where the colour
    replaces that material colour: values, not structure, so one compiled program serves every
    mode and face."""

    colors: Float[Array, "N C"]
    front: Float[Array, "4"]
    back: Float[Array, "4"]

    def __check_init__(self):
        if np.ndim(self.colors) != 2 or np.shape(self.colors)[1] not in (3, 4):
            raise ValueError(f"ColorMaterial.colors: must have shape (N, 3) or (N, 4); got {np.shape(self.colors)}")
        _check_shapes(self, {"front": (4,), "back": (4,)})

    @staticmethod
    def masks(mode: str, face: str) -> tuple[np.ndarray, np.ndarray]:
        """The (front, back) masks of glColorMaterial(face, mode)."""
        names = ("ambient", "diffuse") if mode == "ambient_and_diffuse" else (mode,)
        mask = np.array([float(n in names) for n in COLOR_MATERIAL_SLOTS])
        return mask * (face != "back"), mask * (face != "front")

    def rgba(self) -> Float[Array, "N 4"]:
        """The colours as RGBA."""
        colors = jnp.asarray(self.colors)
        if colors.shape[1] == 4:
            return colors
        return jnp.concatenate([colors, jnp.ones_like(colors[:, :1])], axis=1)


class CameraResponse(eqx.Module):
    """What the camera does to GL's colours: `exposure`, a gain ≥ 0 on every pixel's RGB."""

    exposure: Float[Array, ""]

    def __check_init__(self):
        _check_shapes(self, {"exposure": ()})

    def gain(self) -> Float[Array, "4"]:
        """The factor on an RGBA colour: (e, e, e, 1)."""
        e = jnp.asarray(self.exposure)
        return jnp.stack([e, e, e, jnp.ones_like(e)])


class Lighting(eqx.Module):
    """Everything a lighting fit can change, as one pytree: the light model, the lights in file
    order, each object's front (GL_FRONT) and back (GL_BACK) material in file order, the
    camera's response to the image GL makes, and each object's colour material (None where
    GL_COLOR_MATERIAL is off; left out, it is off for every object)."""

    light_model: LightModel
    lights: tuple[Light, ...]
    materials: tuple[Material, ...]
    back_materials: tuple[Material, ...]
    camera: CameraResponse
    color_materials: tuple[ColorMaterial | None, ...] = ()

    def __check_init__(self):
        if len(self.materials) != len(self.back_materials):
            raise ValueError(
                f"Lighting: {len(self.materials)} materials but {len(self.back_materials)} back materials; "
                "give one of each per object"
            )
        if self.color_materials and len(self.color_materials) != len(self.materials):
            raise ValueError(
                f"Lighting: {len(self.color_materials)} colour materials for {len(self.materials)} objects; "
                "give one (or None) per object, or none at all"
            )

    def color_material(self, k: int) -> ColorMaterial | None:
        """Object `k`'s colour material, or None."""
        return self.color_materials[k] if self.color_materials else None


def to_jax(tree):
    """A copy of `tree` with every array leaf a JAX array: floats in the default float dtype
    (float32, or float64 under jax_enable_x64), integers as int32."""

    # cast in NumPy and put: jnp.asarray of a NumPy array runs a compiled program per new shape
    def convert(x):
        x = np.asarray(x)
        if np.issubdtype(x.dtype, np.floating):
            return jax.device_put(x.astype(jnp.result_type(float), copy=False))
        return jax.device_put(x.astype(np.int32, copy=False) if np.issubdtype(x.dtype, np.integer) else x)

    return jax.tree_util.tree_map(convert, tree)
