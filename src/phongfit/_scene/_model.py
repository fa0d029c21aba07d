"""The scene: a camera, GL's lighting state, and the objects drawn under it."""

import dataclasses
from typing import Any, Literal

import jax
import numpy as np

from .._camera import Camera
from .._errors import ArgumentError
from .._meshes import Mesh
from .._plain import widened
from .._state import CameraResponse, ColorMaterial, Light, Lighting, LightModel, Material
from .keys import FRAMES

Normalize = bool | Literal["rescale"]


@dataclasses.dataclass(frozen=True)
class SceneObject:
    """One glBegin/glEnd batch: a mesh drawn under `model_matrix` with its own material, the
    lights enabled while it is drawn (GL indices), GL_NORMALIZE / GL_RESCALE_NORMAL, the shade
    model, "vertex" lighting (GL's) or "pixel" lighting (the same equation per pixel), and
    glColorMaterial's mode (None: GL_COLOR_MATERIAL off) and face."""

    name: str
    mesh: Mesh
    model_matrix: np.ndarray
    lights: tuple[int, ...]
    normalize: Normalize
    shade_model: Literal["smooth", "flat"]
    lighting: Literal["vertex", "pixel"]
    material: Material
    back_material: Material
    back_keys: tuple[str, ...] = ()  # what back_material sets; the rest follows `material`
    color_material: str | None = None
    color_material_face: str = "front_and_back"
    mesh_source: Any = None  # the file's `mesh` value, a mesh file's path made absolute


@dataclasses.dataclass(frozen=True)
class Scene:
    camera: Camera
    light_model: LightModel
    lights: tuple[Light, ...]
    objects: tuple[SceneObject, ...]
    source: str = "<scene>"

    @property
    def lighting(self) -> Lighting:
        """The pytree the evaluator is a function of (values as numpy arrays)."""
        color_materials = tuple(_color_material(o) for o in self.objects)
        return Lighting(
            self.light_model,
            self.lights,
            tuple(o.material for o in self.objects),
            tuple(o.back_material for o in self.objects),
            CameraResponse(np.asarray(self.camera.exposure)),
            color_materials if any(c is not None for c in color_materials) else (),
        )

    def with_lighting(self, lighting: Lighting) -> "Scene":
        """The same scene with the values of `lighting` as float64 numpy arrays: a float32 value as
        its shortest decimal (`_plain.widened`), which a file then holds as it is."""
        lighting = jax.tree_util.tree_map(lambda x: np.asarray(widened(x), dtype=np.float64), lighting)
        objects = tuple(
            dataclasses.replace(
                o, material=front, back_material=back, mesh=_with_colors(o.mesh, lighting.color_material(k))
            )
            for k, (o, front, back) in enumerate(zip(self.objects, lighting.materials, lighting.back_materials))
        )
        return dataclasses.replace(
            self,
            camera=dataclasses.replace(self.camera, exposure=float(lighting.camera.exposure)),
            light_model=lighting.light_model,
            lights=lighting.lights,
            objects=objects,
        )

    def light_position(self, index: int) -> int | None:
        """Where GL_LIGHT`index` is in `lights`, or None."""
        return next((k for k, light in enumerate(self.lights) if light.index == index), None)

    def light(self, index: int) -> Light:
        """The light with GL index `index` (GL_LIGHT`index`); a KeyError names the lights there are."""
        k = self.light_position(index)
        if k is None:
            raise KeyError(
                f"no GL_LIGHT{index} in the scene (lights: {', '.join(str(x.index) for x in self.lights) or 'none'})"
            )
        return self.lights[k]

    def object_position(self, name: str) -> int | None:
        """Where the object named `name`, or at position `name` (digits), is in `objects`, or None."""
        if name.isdigit():
            return int(name) if int(name) < len(self.objects) else None
        return next((k for k, o in enumerate(self.objects) if o.name == name), None)

    def light_slots(self, obj: SceneObject) -> tuple[int, ...]:
        """Positions in `lights` of the lights enabled while `obj` is drawn."""
        return tuple(self.light_position(i) for i in obj.lights)

    def with_light_frame(self, index: int, frame: str, reference: Camera | None = None) -> "Scene":
        """The scene with GL_LIGHT`index` set in `frame` ("eye" or "world"), its position and spot
        direction re-expressed so that the `reference` camera (default: the scene's) still sees
        the light where it was: the same light, read in the other frame."""
        if frame not in FRAMES:
            raise ArgumentError("frame", "", f"must be one of {', '.join(FRAMES)}; got {frame!r}")
        k = self.light_position(index)
        light = self.light(index)
        if light.frame == frame:
            return self
        view = (reference or self.camera).view_matrix()
        model = np.asarray(light.model_matrix)
        change = np.linalg.inv(model) @ (np.linalg.inv(view) if frame == "world" else view) @ model
        p = change @ light.homogeneous
        moved = dataclasses.replace(
            light,
            frame=frame,
            position=p[:3] if light.directional else p[:3] * (light.w / p[3]),  # w kept: the same kind
            spot_direction=change[:3, :3] @ np.asarray(light.spot_direction),
        )
        return dataclasses.replace(self, lights=(*self.lights[:k], moved, *self.lights[k + 1 :]))


def _color_material(obj: SceneObject) -> ColorMaterial | None:
    if obj.color_material is None:
        return None
    return ColorMaterial(obj.mesh.colors, *ColorMaterial.masks(obj.color_material, obj.color_material_face))


def _with_colors(mesh: Mesh, color_material: ColorMaterial | None) -> Mesh:
    """The mesh with the colours of `color_material` (a fitted value), where there is one."""
    return mesh if color_material is None else dataclasses.replace(mesh, colors=color_material.colors)
