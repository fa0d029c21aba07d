"""The scene file: TOML or JSON with GL's names, GL's defaults for every key left out, and every
value checked before any work is done (see the README's "Scene files" for the reference)."""

import dataclasses
import difflib
import importlib.resources
import json
import math
import pathlib
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
import trimesh

from ._camera import Camera
from ._errors import SceneError
from ._lighting import LightModel, Lighting
from ._lights import Light, default_light_colours
from ._limits import over
from ._materials import Material
from ._meshes import MESH_FORMATS, PRIMITIVES, Mesh, from_trimesh, load_mesh_file

Normalize = bool | Literal["rescale"]
# the largest magnitude a number may have: its square, and the product of two, stay finite in
# float32 (3.4e38), so that distances, dot products and colour products never overflow
MAX_MAGNITUDE = 1e18


@dataclasses.dataclass(frozen=True)
class SceneObject:
    """One glBegin/glEnd batch: a mesh drawn under `model_matrix` with its own material, the
    lights enabled while it is drawn (GL indices), GL_NORMALIZE / GL_RESCALE_NORMAL, the shade
    model, and "vertex" lighting (GL's) or "pixel" lighting (the same equation per pixel)."""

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
        return Lighting(
            self.light_model,
            self.lights,
            tuple(o.material for o in self.objects),
            tuple(o.back_material for o in self.objects),
        )

    def with_lighting(self, lighting: Lighting) -> "Scene":
        """The same scene with the values of `lighting` (as float64 numpy arrays)."""
        lighting = _to_numpy(lighting)
        objects = tuple(
            dataclasses.replace(o, material=front, back_material=back)
            for o, front, back in zip(self.objects, lighting.materials, lighting.back_materials)
        )
        return dataclasses.replace(
            self, light_model=lighting.light_model, lights=lighting.lights, objects=objects
        )

    def light_slots(self, obj: SceneObject) -> tuple[int, ...]:
        """Positions in `lights` of the lights enabled while `obj` is drawn."""
        slot = {light.index: k for k, light in enumerate(self.lights)}
        return tuple(slot[i] for i in obj.lights)


def _to_numpy(tree):
    import jax

    return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=np.float64), tree)


def load_scene(source: str | pathlib.Path | Mapping[str, Any]) -> Scene:
    """A scene from a .toml or .json file, or from a dict of the same structure.

    Raises `SceneError` (one line: file, key, what is valid) on anything GL would refuse or that
    the format does not know; mesh paths resolve relative to the scene file (or the working
    folder for a dict).
    """
    if isinstance(source, Mapping):
        return _Reader("<dict>", pathlib.Path.cwd()).scene(source)
    path = pathlib.Path(source)
    name = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise SceneError(name, "", f"cannot read the scene file ({_reason(error)})") from None
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, RecursionError) as error:
            raise SceneError(name, "", f"not valid TOML ({error})") from None
    elif path.suffix.lower() == ".json":
        try:
            data = json.loads(text, object_pairs_hook=lambda pairs: _unique_keys(name, pairs))
        except (json.JSONDecodeError, RecursionError) as error:
            raise SceneError(name, "", f"not valid JSON ({error})") from None
    else:
        raise SceneError(name, "", "a scene file ends in .toml or .json")
    return _Reader(name, path.resolve().parent).scene(data)


def with_camera(scene: Scene, overrides: Mapping[str, Any], source: str = "<camera>") -> Scene:
    """The scene seen through its camera with the keys of `overrides` changed (checked as a
    [camera] table is)."""
    c = scene.camera
    current = {k: getattr(c, k) for k in _CAMERA_KEYS}
    current = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in current.items()}
    reader = _Reader(source, pathlib.Path.cwd())
    table = reader.table(overrides, "camera", _CAMERA_KEYS)
    if not {"width", "height"}.isdisjoint(table) and "aspect" not in table:
        current.pop("aspect")
    return dataclasses.replace(scene, camera=reader.camera({**current, **table}))


def default_scene() -> Scene:
    """The lecture's ShadedCylinder, shipped with the package."""
    resource = importlib.resources.files("phongfit") / "scenes" / "shaded_cylinder.toml"
    with importlib.resources.as_file(resource) as path:
        return load_scene(path)


def _unique_keys(source: str, pairs: list[tuple[str, Any]]) -> dict:
    """A JSON object, refused if it names a key twice (JSON would keep the last quietly; TOML
    refuses)."""
    table = {}
    for key, value in pairs:
        if key in table:
            raise SceneError(source, key, "given twice in one table; give each key once")
        table[key] = value
    return table


def _reason(error: Exception) -> str:
    return getattr(error, "strerror", None) or str(error)


_CAMERA_KEYS = ("eye", "center", "up", "fovy", "near", "far", "width", "height", "aspect", "clear_color")
_LIGHT_MODEL_KEYS = ("ambient", "local_viewer", "two_side", "specular")
_LIGHT_KEYS = (
    "index", "frame", "position", "ambient", "diffuse", "specular", "spot_direction",
    "spot_cutoff", "spot_exponent", "constant_attenuation", "linear_attenuation",
    "quadratic_attenuation", "enabled", "model_matrix",
)
_OBJECT_KEYS = (
    "name", "mesh", "model_matrix", "lights", "normalize", "shade_model", "lighting",
    "material", "back_material",
)
_MATERIAL_KEYS = ("ambient", "diffuse", "ambient_and_diffuse", "specular", "emission", "shininess")
_PRIMITIVE_COUNTS = {"strips": (3, 2**40), "major_sections": (3, 2**40), "minor_sections": (3, 2**40), "subdivisions": (0, 20)}
_MATERIAL_DEFAULTS = {
    "ambient": (0.2, 0.2, 0.2, 1.0),
    "diffuse": (0.8, 0.8, 0.8, 1.0),
    "specular": (0.0, 0.0, 0.0, 1.0),
    "emission": (0.0, 0.0, 0.0, 1.0),
    "shininess": 0.0,
}


class _Reader:
    """Reads one scene's data, naming `source` and the key in every error."""

    def __init__(self, source: str, base: pathlib.Path):
        self.source = source
        self.base = base

    def fail(self, key: str, message: str):
        raise SceneError(self.source, key, message)

    # -- sections ------------------------------------------------------------------------

    def scene(self, data: Any) -> Scene:
        data = self.table(data, "", ("camera", "light_model", "lights", "objects"))
        camera = self.camera(self.table(data.get("camera", {}), "camera", _CAMERA_KEYS))
        light_model = self.light_model(self.table(data.get("light_model", {}), "light_model", _LIGHT_MODEL_KEYS))
        lights = tuple(self.light(item, f"lights[{k}]", k) for k, item in enumerate(self.array(data, "lights")))
        seen: dict[int, int] = {}
        for k, light in enumerate(lights):
            if light.index in seen:
                self.fail(f"lights[{k}].index", f"GL_LIGHT{light.index} is already lights[{seen[light.index]}]; each index 0-7 once")
            seen[light.index] = k
        enabled = tuple(light.index for light in lights if light.enabled)
        objects = tuple(
            self.object(item, f"objects[{k}]", k, seen, enabled) for k, item in enumerate(self.array(data, "objects"))
        )
        names: dict[str, int] = {}
        for k, obj in enumerate(objects):
            if obj.name in names:
                self.fail(f"objects[{k}].name", f"{obj.name!r} is already the name of objects[{names[obj.name]}]; names are unique")
            names[obj.name] = k
        return Scene(camera, light_model, lights, objects, self.source)

    def camera(self, t: dict) -> Camera:
        eye = self.floats(t.get("eye", (0.0, 0.0, 10.0)), "camera.eye", 3)
        center = self.floats(t.get("center", (0.0, 0.0, 0.0)), "camera.center", 3)
        up = self.floats(t.get("up", (0.0, 1.0, 0.0)), "camera.up", 3)
        forward = center - eye
        if not np.linalg.norm(forward):  # zero, or too short to normalise
            self.fail("camera.center", "equals camera.eye; gluLookAt needs a direction to look in")
        if not np.linalg.norm(np.cross(forward / np.linalg.norm(forward), up)):
            self.fail("camera.up", "is parallel to center - eye; gluLookAt needs an up vector off the line of sight")
        fovy = self.number(t.get("fovy", 30.0), "camera.fovy", low=0.0, high=180.0, open_low=True, open_high=True)
        near = self.number(t.get("near", 1.0), "camera.near", low=0.0, open_low=True)
        far = self.number(t.get("far", 20.0), "camera.far", low=0.0, open_low=True)
        if far <= near:
            self.fail("camera.far", f"must be greater than camera.near ({near:g}); got {far:g}")
        width = self.integer(t.get("width", 256), "camera.width", 1, 65536)
        height = self.integer(t.get("height", 256), "camera.height", 1, 65536)
        if message := over(width * height, "pixels", "PHONGFIT_MAX_PIXELS"):
            self.fail("camera.width", f"{width}x{height} is {message}")
        aspect = self.number(t["aspect"], "camera.aspect", low=0.0, open_low=True) if "aspect" in t else width / height
        clear = self.colour(t.get("clear_color", (0.0, 0.0, 0.0, 0.0)), "camera.clear_color")
        return Camera(eye, center, up, fovy, near, far, width, height, aspect, clear)

    def light_model(self, t: dict) -> LightModel:
        return LightModel(
            ambient=self.colour(t.get("ambient", (0.2, 0.2, 0.2, 1.0)), "light_model.ambient"),
            local_viewer=self.boolean(t.get("local_viewer", False), "light_model.local_viewer"),
            two_side=self.boolean(t.get("two_side", False), "light_model.two_side"),
            specular=self.choice(t.get("specular", "blinn"), "light_model.specular", ("blinn", "phong")),
        )

    def light(self, item: Any, key: str, position_in_list: int) -> Light:
        t = self.table(item, key, _LIGHT_KEYS)
        index = self.integer(t.get("index", position_in_list), f"{key}.index", 0, 7)
        colours = default_light_colours(index)
        position = self.floats(t.get("position", (0.0, 0.0, 1.0, 0.0)), f"{key}.position", 4)
        w = position[3]
        if w != 0 and (abs(w) < 1 / MAX_MAGNITUDE or np.abs(position[:3] / w).max() > MAX_MAGNITUDE):
            self.fail(f"{key}.position", f"the point xyz/w is beyond {MAX_MAGNITUDE:g} (w = {w:g}); "
                      "give w = 0 for a light at infinity")
        cutoff = self.number(t.get("spot_cutoff", 180.0), f"{key}.spot_cutoff")
        if not (0.0 <= cutoff <= 90.0 or cutoff == 180.0):
            self.fail(f"{key}.spot_cutoff", f"must be in [0, 90] or exactly 180; got {cutoff:g}")
        spot_direction = self.floats(t.get("spot_direction", (0.0, 0.0, -1.0)), f"{key}.spot_direction", 3)
        if cutoff != 180.0 and not np.any(spot_direction):
            self.fail(f"{key}.spot_direction", "is the zero vector; a spot light needs a direction")

        def attenuation(name, default):
            return self.number(t.get(name, default), f"{key}.{name}", low=0.0)

        return Light(
            position=position,
            ambient=self.colour(t.get("ambient", colours["ambient"]), f"{key}.ambient"),
            diffuse=self.colour(t.get("diffuse", colours["diffuse"]), f"{key}.diffuse"),
            specular=self.colour(t.get("specular", colours["specular"]), f"{key}.specular"),
            spot_direction=spot_direction,
            spot_cutoff=np.float64(cutoff),
            spot_exponent=np.float64(self.number(t.get("spot_exponent", 0.0), f"{key}.spot_exponent", 0.0, 128.0)),
            constant_attenuation=np.float64(attenuation("constant_attenuation", 1.0)),
            linear_attenuation=np.float64(attenuation("linear_attenuation", 0.0)),
            quadratic_attenuation=np.float64(attenuation("quadratic_attenuation", 0.0)),
            model_matrix=self.matrix(t.get("model_matrix", np.eye(4).tolist()), f"{key}.model_matrix"),
            index=index,
            frame=self.choice(t.get("frame", "eye"), f"{key}.frame", ("eye", "world")),
            enabled=self.boolean(t.get("enabled", True), f"{key}.enabled"),
            directional=bool(position[3] == 0),
            spot=cutoff != 180.0,
        )

    def object(self, item: Any, key: str, k: int, defined: dict[int, int], enabled: tuple[int, ...]) -> SceneObject:
        t = self.table(item, key, _OBJECT_KEYS)
        name = t.get("name", f"object{k}")
        if not isinstance(name, str) or not name or name.isdigit() or "." in name:
            self.fail(f"{key}.name", f"must be a non-empty string, not all digits and without '.'; got {name!r}")
        if "mesh" not in t:
            self.fail(f"{key}.mesh", "is required: a primitive table, a mesh file or inline arrays")
        lights = enabled
        if "lights" in t:
            lights = tuple(self.integer(i, f"{key}.lights[{j}]", 0, 7) for j, i in enumerate(self.list(t["lights"], f"{key}.lights")))
            for j, i in enumerate(lights):
                if i not in defined:
                    self.fail(f"{key}.lights[{j}]", f"GL_LIGHT{i} is not in [[lights]] (defined: {sorted(defined) or 'none'})")
            if len(set(lights)) != len(lights):
                self.fail(f"{key}.lights", f"lists a light twice: {list(lights)}")
        normalize = t.get("normalize", False)
        if normalize != "rescale" and not isinstance(normalize, bool):
            self.fail(f"{key}.normalize", f'must be true, false or "rescale"; got {normalize!r}')
        material = self.material(t.get("material", {}), f"{key}.material", _MATERIAL_DEFAULTS)
        back, back_keys = material, ()
        if "back_material" in t:
            front_values = {n: getattr(material, n) for n in _MATERIAL_DEFAULTS}
            back = self.material(t["back_material"], f"{key}.back_material", front_values)
            given = set(t["back_material"]) | ({"ambient", "diffuse"} if "ambient_and_diffuse" in t["back_material"] else set())
            back_keys = tuple(n for n in _MATERIAL_DEFAULTS if n in given)
        return SceneObject(
            name=name,
            mesh=self.mesh(t["mesh"], f"{key}.mesh"),
            mesh_source=str(self.base / t["mesh"]) if isinstance(t["mesh"], str) else t["mesh"],
            model_matrix=self.matrix(t.get("model_matrix", np.eye(4).tolist()), f"{key}.model_matrix"),
            lights=lights,
            normalize=normalize,
            shade_model=self.choice(t.get("shade_model", "smooth"), f"{key}.shade_model", ("smooth", "flat")),
            lighting=self.choice(t.get("lighting", "vertex"), f"{key}.lighting", ("vertex", "pixel")),
            material=material,
            back_material=back,
            back_keys=back_keys,
        )

    def material(self, item: Any, key: str, defaults: Mapping[str, Any]) -> Material:
        """glMaterial on GL_FRONT_AND_BACK (or GL_BACK over it): keys left out keep `defaults`."""
        t = self.table(item, key, _MATERIAL_KEYS)
        values = dict(defaults)
        if "ambient_and_diffuse" in t:
            for name in ("ambient", "diffuse"):
                if name in t:
                    self.fail(f"{key}.{name}", "given together with ambient_and_diffuse; give one or the other")
            values["ambient"] = values["diffuse"] = t["ambient_and_diffuse"]
            names = {"ambient": "ambient_and_diffuse", "diffuse": "ambient_and_diffuse"}
        else:
            names = {}
        values.update({n: t[n] for n in _MATERIAL_DEFAULTS if n in t})
        colour = {n: self.colour(values[n], f"{key}.{names.get(n, n)}") for n in ("ambient", "diffuse", "specular", "emission")}
        shininess = self.number(values["shininess"], f"{key}.shininess", 0.0, 128.0)
        return Material(**colour, shininess=np.float64(shininess))

    def mesh(self, item: Any, key: str) -> Mesh:
        if isinstance(item, str):
            path = self.base / item
            if path.suffix.lower() not in MESH_FORMATS:
                self.fail(key, f"mesh file {str(path)!r}: not a mesh format read here; use {', '.join(MESH_FORMATS)}")
            if not path.is_file():
                self.fail(key, f"mesh file {str(path)!r} does not exist")
            try:
                mesh = load_mesh_file(path)
            except Exception as error:  # trimesh raises many kinds of error on a bad file
                self.fail(key, f"cannot read mesh file {str(path)!r} ({error})")
            return self.checked_mesh(mesh, key, f"mesh file {str(path)!r}")
        t = self.table(item, key, None)
        if "primitive" in t:
            name = self.choice(t["primitive"], f"{key}.primitive", tuple(PRIMITIVES))
            defaults, build, size = PRIMITIVES[name]
            self.table(t, key, ("primitive", *defaults))
            params = {}
            for p, default in defaults.items():
                value = t.get(p, default)
                if isinstance(default, int):
                    params[p] = self.integer(value, f"{key}.{p}", *_PRIMITIVE_COUNTS[p])
                elif isinstance(default, float):
                    params[p] = self.number(value, f"{key}.{p}", low=0.0, open_low=True)
                else:
                    params[p] = self.floats(value, f"{key}.{p}", len(default), positive=True)
            self.within_caps(key, *size(params), f"this {name}")  # before it is built
            return self.checked_mesh(build(params), key)
        self.table(t, key, ("vertices", "normals", "faces"))
        for required in ("vertices", "faces"):
            if required not in t:
                self.fail(f"{key}.{required}", 'is required (or give a "primitive", or a mesh file name)')
        vertices = self.rows(t["vertices"], f"{key}.vertices", float, "PHONGFIT_MAX_VERTICES")
        faces = self.rows(t["faces"], f"{key}.faces", int, "PHONGFIT_MAX_FACES")
        if "normals" in t:
            normals = self.rows(t["normals"], f"{key}.normals", float, "PHONGFIT_MAX_VERTICES")
            if normals.shape != vertices.shape:
                self.fail(f"{key}.normals", f"has {len(normals)} rows; one per vertex ({len(vertices)}) is needed")
        else:
            self.checked_mesh(Mesh(vertices, vertices, faces), key)  # faces in range before trimesh reads them
            normals = from_trimesh(trimesh.Trimesh(vertices, faces, process=False)).normals
        return self.checked_mesh(Mesh(vertices, normals, faces), key)

    def within_caps(self, key: str, vertices: int, faces: int, what: str) -> None:
        for count, kind, variable in ((vertices, "vertices", "PHONGFIT_MAX_VERTICES"), (faces, "faces", "PHONGFIT_MAX_FACES")):
            if message := over(count, kind, variable):
                self.fail(key, f"{what} has {message}")

    def checked_mesh(self, mesh: Mesh, key: str, source: str = "") -> Mesh:
        """`source`: the mesh file the mesh came from, named in the message."""
        lead = f"{source}: " if source else ""
        v = len(mesh.vertices)
        if v == 0:
            self.fail(key, f"{lead}the mesh has no vertices")
        self.within_caps(key, v, len(mesh.faces), f"{lead}the mesh")
        if mesh.faces.size and (mesh.faces.min() < 0 or mesh.faces.max() >= v):
            bad = int(mesh.faces.max() if mesh.faces.max() >= v else mesh.faces.min())
            self.fail(key, f"{lead}a face indexes vertex {bad}; valid are 0-{v - 1}")
        if not (np.all(np.isfinite(mesh.vertices)) and np.all(np.isfinite(mesh.normals))):
            self.fail(key, f"{lead}the mesh has a NaN or infinite coordinate")
        return mesh

    # -- values --------------------------------------------------------------------------

    def table(self, value: Any, key: str, allowed: Sequence[str] | None) -> dict:
        if not isinstance(value, Mapping):
            self.fail(key or "<top level>", f"must be a table; got {_type(value)}")
        if allowed is not None:
            for name in value:
                if name not in allowed:
                    close = difflib.get_close_matches(str(name), allowed, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(allowed)}"
                    self.fail(f"{key}.{name}" if key else str(name), f"unknown key{hint}")
        return dict(value)

    def array(self, data: dict, key: str) -> list:
        return self.list(data.get(key, []), key)

    def list(self, value: Any, key: str) -> list:
        if not isinstance(value, (list, tuple)):
            self.fail(key, f"must be an array; got {_type(value)}")
        return list(value)

    def number(self, value: Any, key: str, low=None, high=None, open_low=False, open_high=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number; got {_type(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(key, f"must be finite; got {x}")
        if abs(x) > MAX_MAGNITUDE:
            self.fail(key, f"must be at most {MAX_MAGNITUDE:g} in magnitude (float32 squares overflow beyond); got {x:g}")
        below = low is not None and (x <= low if open_low else x < low)
        above = high is not None and (x >= high if open_high else x > high)
        if below or above:
            lo = "(" if open_low else "["
            hi = ")" if open_high else "]"
            span = f"{lo}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{hi}"
            self.fail(key, f"must be in {span}; got {x:g}")
        return x

    def integer(self, value: Any, key: str, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                self.fail(key, f"must be a whole number in [{low}, {high}]; got {value!r}")
        if not low <= value <= high:
            self.fail(key, f"must be in [{low}, {high}]; got {value}")
        return value

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false; got {value!r}")
        return value

    def choice(self, value: Any, key: str, options: Sequence[str]) -> str:
        if value not in options or not isinstance(value, str):
            close = difflib.get_close_matches(str(value), options, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.fail(key, f"must be one of {', '.join(repr(o) for o in options)}; got {value!r}{hint}")
        return value

    def floats(self, value: Any, key: str, n: int, positive: bool = False) -> np.ndarray:
        items = self.list(value, key)
        if len(items) != n:
            self.fail(key, f"must have {n} numbers; got {len(items)}")
        low = 0.0 if positive else None
        return np.array([self.number(x, f"{key}[{j}]", low=low, open_low=positive) for j, x in enumerate(items)])

    def colour(self, value: Any, key: str) -> np.ndarray:
        """RGBA; an RGB triple gets alpha 1. GL never clamps colours on input."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        items = self.list(value, key)
        if len(items) not in (3, 4):
            self.fail(key, f"must be RGBA (4 numbers) or RGB (3); got {len(items)} numbers")
        rgba = [self.number(x, f"{key}[{j}]") for j, x in enumerate(items)]
        return np.array(rgba + [1.0] * (4 - len(rgba)))

    def matrix(self, value: Any, key: str) -> np.ndarray:
        rows = self.list(value, key)
        if len(rows) != 4:
            self.fail(key, f"must be 4 rows of 4 numbers (row-major); got {len(rows)} rows")
        m = np.array([self.floats(r, f"{key}[{i}]", 4) for i, r in enumerate(rows)])
        if abs(np.linalg.det(m[:3, :3])) < 1e-12 * max(1.0, np.abs(m[:3, :3]).max() ** 3):
            self.fail(key, "its upper 3x3 is singular; normals need its inverse")
        return m

    def rows(self, value: Any, key: str, kind: type, variable: str) -> np.ndarray:
        items = self.list(value, key)
        if message := over(len(items), "rows", variable):
            self.fail(key, f"has {message}")
        if kind is float:
            out = [self.floats(r, f"{key}[{i}]", 3) for i, r in enumerate(items)]
            return np.array(out, dtype=np.float64).reshape(-1, 3)
        out = [[self.integer(x, f"{key}[{i}][{j}]", 0, 2**62) for j, x in enumerate(self.list(r, f"{key}[{i}]"))] for i, r in enumerate(items)]
        for i, r in enumerate(out):
            if len(r) != 3:
                self.fail(f"{key}[{i}]", f"a face has 3 vertex indices; got {len(r)}")
        return np.array(out, dtype=np.int64).reshape(-1, 3)


def _type(value: Any) -> str:
    return {bool: "a boolean", str: "a string", int: "a number", float: "a number", type(None): "nothing"}.get(
        type(value), "a table" if isinstance(value, Mapping) else "an array" if isinstance(value, (list, tuple)) else type(value).__name__
    )
