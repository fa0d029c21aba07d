"""Free parameters: dotted scene-file paths ↔ leaves of the lighting pytree, each with its
bounded reparameterisation; and `parametrize`, the door for JAX users."""

import dataclasses
import difflib
from collections.abc import Callable, Sequence
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._errors import ArgumentError
from ._image import Renderer, prepare
from ._scene import Scene, keys
from ._state import Lighting, to_jax
from ._transforms import AbstractTransform, Interval, NonNegative, Scaled, UnitVector

Kind = Literal["light", "material", "light_model", "camera"]


@dataclasses.dataclass(frozen=True)
class Slot:
    """Where a value lives in the lighting pytree: `getattr(lighting.<field>[index], attr)` (or
    `lighting.<field>.<attr>` for the light model and the camera), and the components of that
    leaf it fills (RGB of an RGBA colour), or all of it. Compared by value, so that two fits of
    the same structure share one compiled solver."""

    field: str
    index: int
    attr: str
    components: tuple[int, int] | None = None

    def where(self, lighting: Lighting) -> Array:
        owner = getattr(lighting, self.field)
        return getattr(owner[self.index] if isinstance(owner, tuple) else owner, self.attr)

    def get(self, lighting: Lighting) -> Array:
        leaf = self.where(lighting)
        return leaf if self.components is None else leaf[slice(*self.components)]

    def set(self, lighting: Lighting, value: Array) -> Lighting:
        leaf = self.where(lighting)
        new = value if self.components is None else leaf.at[slice(*self.components)].set(value)
        return eqx.tree_at(self.where, lighting, new.astype(leaf.dtype))


_RGB = (0, 3)  # RGB of RGBA


@dataclasses.dataclass(frozen=True)
class Target:
    """What a free path names, parsed once: a `kind` of owner ("light", "material", "light_model"
    or "camera"), which one (`index`: the GL light index, or the object's position in the
    scene; `side`: "material" or "back_material"), and the scene-file `key` (a light's frame is a
    key too, though not a continuous value)."""

    kind: Kind
    key: str
    index: int = 0
    side: str = "material"

    @property
    def is_frame(self) -> bool:
        return self.kind == "light" and self.key == "frame"


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One free path: what it names, the slots its value is written to (two for a tied
    ambient_and_diffuse, or a front material whose back follows it), the transform from the
    solver's unknowns, and the group of values it belongs to, in words."""

    path: str
    target: Target
    slots: tuple[Slot, ...]
    transform: AbstractTransform
    group: str

    @property
    def stepwise(self) -> bool:
        """Whether the value changes the image only in steps (a spot cutoff): no gradient follows it."""
        return getattr(self.transform, "stepwise", False)

    @property
    def is_light_position(self) -> bool:
        """A positional light's position (three unknowns; a directional one's has two)."""
        return self.target.kind == "light" and self.target.key == "position" and self.transform.size == 3

    def get(self, lighting: Lighting) -> Array:
        return self.slots[0].get(lighting)

    def set(self, lighting: Lighting, value: Array) -> Lighting:
        for slot in self.slots:
            lighting = slot.set(lighting, value)
        return lighting


def _fail(path: str, message: str):
    raise ArgumentError("free", path, message)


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


def parse(scene: Scene, path: str) -> Target:
    """The `Target` a dotted path names (`lights.N.KEY`, `objects.NAME.material.KEY`,
    `objects.NAME.back_material.KEY`, `light_model.ambient`, `camera.exposure`; objects by name or
    position), or a SceneError saying what is valid."""
    tokens = path.split(".")
    head = _pick(path, tokens[0], ("lights", "objects", "light_model", "camera"))
    if head == "camera":
        if tokens[1:] != ["exposure"]:
            _fail(path, "the camera's free value is camera.exposure")
        return Target("camera", "exposure")
    if head == "light_model":
        if tokens[1:] != ["ambient"]:
            _fail(path, "the light model's free value is light_model.ambient")
        return Target("light_model", "ambient")
    if len(tokens) < 3:
        _fail(path, f"name a {head[:-1]} and a value, e.g. lights.0.position or objects.0.material.shininess")
    if head == "lights":
        if not tokens[1].isdigit() or scene.light_position(int(tokens[1])) is None:
            lights = ", ".join(str(light.index) for light in scene.lights) or "none"
            _fail(path, f"no GL_LIGHT{tokens[1]} in the scene (lights: {lights})")
        if len(tokens) != 3:
            _fail(path, f"a light's free values are {', '.join(keys.LIGHT_VALUES)}")
        return Target("light", _pick(path, tokens[2], (*keys.LIGHT_VALUES, "frame")), int(tokens[1]))
    k = scene.object_position(tokens[1])
    if k is None:
        names = [o.name for o in scene.objects]
        _fail(path, f"no object {tokens[1]!r} (objects: {', '.join(names) or 'none'}, or 0-{len(names) - 1})")
    side = _pick(path, tokens[2], keys.SIDES)
    if len(tokens) != 4:
        _fail(path, f"a material's free values are {', '.join(keys.MATERIAL_KEYS)}")
    return Target("material", _pick(path, tokens[3], keys.MATERIAL_KEYS), k, side)


def resolve(scene: Scene, path: str) -> Parameter:
    """The `Parameter` a dotted path names, or a SceneError saying what is valid."""
    target = parse(scene, path)
    if target.kind == "light_model":
        return Parameter(
            path, target, (Slot("light_model", 0, "ambient", _RGB),), NonNegative(1.0, (3,)), "light model ambient"
        )
    if target.kind == "camera":
        return Parameter(path, target, (Slot("camera", 0, "exposure"),), NonNegative(1.0, ()), "camera exposure")
    if target.kind == "light":
        if target.is_frame:
            _fail(path, "a light's frame is a choice, not a continuous value: fit it with phongfit.fit")
        return _light_parameter(scene, path, target)
    return _material_parameter(scene, path, target)


def _light_parameter(scene: Scene, path: str, target: Target) -> Parameter:
    k, key = scene.light_position(target.index), target.key
    light = scene.lights[k]
    group = f"GL_LIGHT{light.index}"
    whole, first_three = Slot("lights", k, key), Slot("lights", k, key, _RGB)
    if key == "position":  # xyz; w, the light's kind, is static
        if light.directional:
            return Parameter(path, target, (whole,), UnitVector.about(light.position), f"{group} position")
        centre, radius = scene_scale(scene)
        # a power of two, so that starts at about the same distance share one compiled solve
        scale = float(2.0 ** np.ceil(np.log2(max(float(np.linalg.norm(light.position / light.w)), radius))))
        return Parameter(path, target, (whole,), Scaled(scale, (3,)), f"{group} position")
    if key in keys.LIGHT_COLOURS:
        return Parameter(path, target, (first_three,), NonNegative(1.0, (3,)), f"{group} colours")
    if key in keys.ATTENUATIONS:
        if light.directional:
            _fail(path, f"GL_LIGHT{light.index} is directional (w = 0): GL does not attenuate it")
        centre, radius = scene_scale(scene)
        distance = max(float(np.linalg.norm(light.position / light.w - centre)), radius)
        scale = float(distance ** -keys.ATTENUATIONS.index(key))
        return Parameter(path, target, (whole,), NonNegative(scale, ()), f"{group} attenuation")
    if not light.spot:
        _fail(path, f"GL_LIGHT{light.index} is not a spot (its spot_cutoff is 180); give it a cutoff in [0, 90] first")
    if key == "spot_direction":
        return Parameter(path, target, (whole,), UnitVector.about(light.spot_direction), f"{group} spot")
    if key == "spot_cutoff":
        return Parameter(path, target, (whole,), Interval(0.0, 90.0, stepwise=True), f"{group} spot")
    return Parameter(path, target, (whole,), Interval(0.0, 128.0), f"{group} spot")


def _material_parameter(scene: Scene, path: str, target: Target) -> Parameter:
    k, key, side = target.index, target.key, target.side
    obj = scene.objects[k]
    if side == "back_material" and not scene.light_model.two_side:
        _fail(path, "light_model.two_side is false, so back faces take the front material")
    names = ("diffuse", "ambient") if key == "ambient_and_diffuse" else (key,)  # starts from diffuse
    slots = []
    for name in names:
        components = None if name == "shininess" else _RGB
        if side == "material":
            slots.append(Slot("materials", k, name, components))
        if side == "back_material" or name not in obj.back_keys:
            slots.append(Slot("back_materials", k, name, components))
    group = f"{obj.name} {side.replace('_', ' ')}"
    if key == "shininess":
        return Parameter(path, target, tuple(slots), Interval(0.0, 128.0), f"{group} shininess")
    return Parameter(path, target, tuple(slots), NonNegative(1.0, (3,)), f"{group} colours")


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
    """The image as a differentiable function of the `free` values, for your own losses.

    **Arguments:**

    - `scene`: the `Scene`; its visibility is traced here, once.
    - `free`: the dotted paths of the values the function takes (see `phongfit.fit`).

    **Returns:**

    `(params, render_fn)`: the free paths' current values (RGB for colours, xyz for positions,
    a unit vector for directions), and `render_fn(params) -> (H, W, 4)`, which `jax.jit`,
    `jax.grad`, `jax.vmap` and `jax.jacfwd` take as they take any function.
    """
    if len(set(free)) != len(free):
        raise ArgumentError("free", "", f"a path is given twice: {list(free)}")
    parameters = tuple(resolve(scene, path) for path in free)
    model = ImageModel(prepare(scene), to_jax(scene.lighting), parameters)
    return {p.path: p.get(model.lighting) for p in parameters}, RenderFunction(model)


def flatten(parameters: Sequence[Parameter]) -> tuple[Callable, Callable, int]:
    """(encode, decode, n): params dict ↔ the solver's flat vector of unknowns; `decode(z, hold)`
    holds the unknowns `hold` marks at their bounds (`AbstractTransform.decode_holding`)."""
    offsets = np.cumsum([0] + [p.transform.size for p in parameters])

    def encode(params) -> np.ndarray:
        return np.concatenate([p.transform.encode(np.asarray(params[p.path])) for p in parameters])

    def decode(z, hold=None):
        pieces = zip(parameters, offsets[:-1], offsets[1:])
        if hold is None:
            return {p.path: p.transform.decode(z[a:b]) for p, a, b in pieces}
        return {p.path: p.transform.decode_holding(z[a:b], hold[a:b]) for p, a, b in pieces}

    return encode, decode, int(offsets[-1])
