"""Free parameters: dotted scene-file paths ↔ leaves of the lighting pytree, each with its
bounded reparameterisation; and `parametrize`, the door for JAX users."""

import dataclasses
import difflib
from collections.abc import Callable, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._errors import SceneError
from ._image import Renderer, prepare
from ._lighting import Lighting, to_jax
from ._scene import Scene
from ._transforms import AbstractTransform, Interval, NonNegative, Scaled, UnitVector

_COLOURS = ("ambient", "diffuse", "specular", "emission")
_ATTENUATIONS = ("constant_attenuation", "linear_attenuation", "quadratic_attenuation")
_LIGHT_KEYS = ("position", "ambient", "diffuse", "specular", *_ATTENUATIONS, "spot_direction", "spot_cutoff", "spot_exponent")
_MATERIAL_KEYS = ("ambient", "diffuse", "ambient_and_diffuse", "specular", "emission", "shininess")


@dataclasses.dataclass(frozen=True)
class Slot:
    """Where a value lives in the lighting pytree: `getattr(lighting.<field>[index], attr)` (or
    `lighting.light_model.<attr>`), and the components of that leaf it fills (RGB of an RGBA
    colour, xyz of a homogeneous position), or all of it. Compared by value, so that two fits of
    the same structure share one compiled solver."""

    field: str
    index: int
    attr: str
    components: tuple[int, int] | None = None

    def where(self, lighting: Lighting) -> Array:
        owner = lighting.light_model if self.field == "light_model" else getattr(lighting, self.field)[self.index]
        return getattr(owner, self.attr)

    def get(self, lighting: Lighting) -> Array:
        leaf = self.where(lighting)
        return leaf if self.components is None else leaf[slice(*self.components)]

    def set(self, lighting: Lighting, value: Array) -> Lighting:
        leaf = self.where(lighting)
        new = value if self.components is None else leaf.at[slice(*self.components)].set(value)
        return eqx.tree_at(self.where, lighting, new.astype(leaf.dtype))


_RGB = (0, 3)  # RGB of RGBA, xyz of xyzw


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One free path: the slots its value is written to (two for a tied ambient_and_diffuse, or
    a front material whose back follows it) and the transform from the solver's unknowns."""

    path: str
    slots: tuple[Slot, ...]
    transform: AbstractTransform
    group: str

    def get(self, lighting: Lighting) -> Array:
        return self.slots[0].get(lighting)

    def set(self, lighting: Lighting, value: Array) -> Lighting:
        for slot in self.slots:
            lighting = slot.set(lighting, value)
        return lighting


def _fail(path: str, message: str):
    raise SceneError("--free", path, message)


def _pick(path: str, token: str, options: Sequence[str]) -> str:
    if token not in options:
        close = difflib.get_close_matches(token, options, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        _fail(path, f"{token!r} is not one of {', '.join(options)}{hint}")
    return token


def scene_scale(scene: Scene) -> tuple[np.ndarray, float]:
    """The centre and radius of the objects' bounding box in world coordinates."""
    points = [o.mesh.vertices @ o.model_matrix[:3, :3].T + o.model_matrix[:3, 3] for o in scene.objects]
    points = np.concatenate(points) if points else np.zeros((1, 3))
    low, high = points.min(0), points.max(0)
    return (low + high) / 2, max(float(np.linalg.norm(high - low)) / 2, 1e-6)


def resolve(scene: Scene, path: str) -> Parameter:
    """The `Parameter` a dotted path names, or a SceneError saying what is valid."""
    tokens = path.split(".")
    head = _pick(path, tokens[0], ("lights", "objects", "light_model"))
    if head == "light_model":
        if tokens[1:] != ["ambient"]:
            _fail(path, "the light model's free value is light_model.ambient")
        return Parameter(path, (Slot("light_model", 0, "ambient", _RGB),), NonNegative(1.0, (3,)), "light model ambient")
    if len(tokens) < 3:
        _fail(path, f"name a {head[:-1]} and a value, e.g. lights.0.position or objects.0.material.shininess")
    if head == "lights":
        return _light_parameter(scene, path, tokens)
    return _material_parameter(scene, path, tokens)


def _light_parameter(scene: Scene, path: str, tokens: list[str]) -> Parameter:
    slots = {str(light.index): k for k, light in enumerate(scene.lights)}
    if tokens[1] not in slots:
        _fail(path, f"no GL_LIGHT{tokens[1]} in the scene (lights: {', '.join(slots) or 'none'})")
    if len(tokens) != 3:
        _fail(path, f"a light's free values are {', '.join(_LIGHT_KEYS)}")
    k, key = slots[tokens[1]], _pick(path, tokens[2], _LIGHT_KEYS)
    light = scene.lights[k]
    group = f"GL_LIGHT{light.index}"

    whole, first_three = Slot("lights", k, key), Slot("lights", k, key, _RGB)
    if key == "position":
        if light.directional:
            transform = UnitVector.about(light.position[:3])
            return Parameter(path, (first_three,), transform, f"{group} position")
        centre, radius = scene_scale(scene)
        # a power of two, so that starts at about the same distance share one compiled solve
        scale = float(2.0 ** np.ceil(np.log2(max(float(np.linalg.norm(light.position[:3] / light.position[3])), radius))))
        return Parameter(path, (first_three,), Scaled(scale, (3,)), f"{group} position")
    if key in _COLOURS:
        return Parameter(path, (first_three,), NonNegative(1.0, (3,)), f"{group} colours")
    if key in _ATTENUATIONS:
        if light.directional:
            _fail(path, f"GL_LIGHT{light.index} is directional (w = 0): GL does not attenuate it")
        centre, radius = scene_scale(scene)
        distance = max(float(np.linalg.norm(light.position[:3] / light.position[3] - centre)), radius)
        scale = float(distance ** -_ATTENUATIONS.index(key))
        return Parameter(path, (whole,), NonNegative(scale, ()), f"{group} attenuation")
    if not light.spot:
        _fail(path, f"GL_LIGHT{light.index} is not a spot (its spot_cutoff is 180); give it a cutoff in [0, 90] first")
    if key == "spot_direction":
        return Parameter(path, (whole,), UnitVector.about(light.spot_direction), f"{group} spot")
    if key == "spot_cutoff":
        return Parameter(path, (whole,), Interval(0.0, 90.0, stepwise=True), f"{group} spot")
    return Parameter(path, (whole,), Interval(0.0, 128.0), f"{group} spot")


def _material_parameter(scene: Scene, path: str, tokens: list[str]) -> Parameter:
    names = {o.name: k for k, o in enumerate(scene.objects)}
    if tokens[1].isdigit() and int(tokens[1]) < len(scene.objects):
        k = int(tokens[1])
    elif tokens[1] in names:
        k = names[tokens[1]]
    else:
        _fail(path, f"no object {tokens[1]!r} (objects: {', '.join(names) or 'none'}, or 0-{len(names) - 1})")
    obj = scene.objects[k]
    side = _pick(path, tokens[2], ("material", "back_material"))
    if len(tokens) != 4:
        _fail(path, f"a material's free values are {', '.join(_MATERIAL_KEYS)}")
    key = _pick(path, tokens[3], _MATERIAL_KEYS)
    if side == "back_material" and not scene.light_model.two_side:
        _fail(path, "light_model.two_side is false, so back faces take the front material")
    keys = ("diffuse", "ambient") if key == "ambient_and_diffuse" else (key,)  # starts from diffuse
    slots = []
    for name in keys:
        components = None if name == "shininess" else _RGB
        if side == "material":
            slots.append(Slot("materials", k, name, components))
        if side == "back_material" or name not in obj.back_keys:
            slots.append(Slot("back_materials", k, name, components))
    group = f"{obj.name} {side.replace('_', ' ')}"
    if key == "shininess":
        return Parameter(path, tuple(slots), Interval(0.0, 128.0), f"{group} shininess")
    return Parameter(path, tuple(slots), NonNegative(1.0, (3,)), f"{group} colours")


class ImageModel(eqx.Module):
    """The image as a function of the free values: `model(params) -> (H, W, 4)`, params a dict
    path → value in the scene file's units, everything else as in the scene. A pytree whose
    arrays (visibility, geometry, the fixed lighting) `eqx.filter_jit` passes as arguments."""

    renderer: Renderer
    lighting: Lighting
    parameters: tuple[Parameter, ...] = eqx.field(static=True)

    def with_params(self, params: dict[str, Array]) -> Lighting:
        lighting = self.lighting
        for p in self.parameters:
            lighting = p.set(lighting, jnp.asarray(params[p.path]))
        return lighting

    def __call__(self, params: dict[str, Array]) -> Float[Array, "H W 4"]:
        return self.renderer(self.with_params(params))


class RenderFunction:
    """`render_fn(params)`: an `ImageModel` as a plain callable, so that `jax.jit(render_fn)`,
    `jax.grad`, `jax.vmap` and `jax.jacfwd` take it as they take any function."""

    def __init__(self, model: ImageModel):
        self.model = model

    def __call__(self, params: dict[str, Array]) -> Float[Array, "H W 4"]:
        return self.model(params)


def parametrize(scene: Scene, free: Sequence[str]) -> tuple[dict[str, Array], RenderFunction]:
    """`(params, render_fn)`: the free paths' current values (RGB for colours, xyz for positions,
    a unit vector for directions) and a differentiable, jit- and vmap-able function of them that
    re-uses the scene's visibility (traced here, once)."""
    if len(set(free)) != len(free):
        raise SceneError("--free", "", f"a path is given twice: {list(free)}")
    parameters = tuple(resolve(scene, path) for path in free)
    model = ImageModel(prepare(scene), to_jax(scene.lighting), parameters)
    return {p.path: p.get(model.lighting) for p in parameters}, RenderFunction(model)


def flatten(parameters: Sequence[Parameter]) -> tuple[Callable, Callable, int]:
    """(encode, decode, n): params dict ↔ the solver's flat vector of unknowns."""
    offsets = np.cumsum([0] + [p.transform.size for p in parameters])

    def encode(params) -> np.ndarray:
        return np.concatenate([p.transform.encode(np.asarray(params[p.path])) for p in parameters])

    def decode(z):
        return {p.path: p.transform.decode(z[a:b]) for p, a, b in zip(parameters, offsets[:-1], offsets[1:])}

    return encode, decode, int(offsets[-1])
