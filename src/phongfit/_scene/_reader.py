"""Reading a scene file: TOML or JSON with GL's names, GL's defaults for every key left out, and
every value checked before any work is done (docs/scene-format.md is the reference)."""

import dataclasses
import importlib.resources
import json
import pathlib
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._camera import Camera
from .._errors import SceneError
from .._limits import over
from .._meshes import MESH_FORMATS, PRIMITIVES, Mesh, load_mesh_file, vertex_normals
from .._state import Light, LightModel, Material
from . import keys
from ._model import Scene, SceneObject
from ._values import MAX_MAGNITUDE, ValueReader


def load_scene(source: str | pathlib.Path | Mapping[str, Any]) -> Scene:
    """A scene from a .toml or .json file, or from a dict of the same structure.

    Raises `SceneError` (one line: file, key, what is valid) on anything GL would refuse or that
    the format does not know; mesh paths resolve relative to the scene file (or the working
    folder for a dict).
    """
    if isinstance(source, Mapping):
        return _Reader("the scene", pathlib.Path.cwd()).scene(source)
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
    current = {k: getattr(c, k) for k in keys.CAMERA_KEYS}
    current = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in current.items()}
    reader = _Reader(source, pathlib.Path.cwd())
    table = reader.table(overrides, "camera", keys.CAMERA_KEYS)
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


_PRIMITIVE_COUNTS = {
    "strips": (3, 2**40),
    "major_sections": (3, 2**40),
    "minor_sections": (3, 2**40),
    "subdivisions": (0, 20),
    ("plane", "subdivisions"): (1, 1024),
}


class _Reader(ValueReader):
    """Reads one scene's data, naming `source` and the key in every error; mesh files are found
    relative to `base`."""

    def __init__(self, source: str, base: pathlib.Path):
        super().__init__(source)
        self.base = base

    # -- sections ------------------------------------------------------------------------

    def scene(self, data: Any) -> Scene:
        data = self.table(data, "", keys.SECTIONS)
        camera = self.camera(self.table(data.get("camera", {}), "camera", keys.CAMERA_KEYS))
        light_model = self.light_model(
            self.table(data.get("light_model", {}), "light_model", tuple(keys.LIGHT_MODEL_DEFAULTS))
        )
        lights = tuple(self.light(item, f"lights[{k}]", k) for k, item in enumerate(self.array(data, "lights")))
        seen = self.unique(
            [light.index for light in lights],
            "lights[{}].index",
            lambda index, first: f"GL_LIGHT{index} is already lights[{first}]; each index 0-7 once",
        )
        enabled = tuple(light.index for light in lights if light.enabled)
        objects = tuple(
            self.object(item, f"objects[{k}]", k, seen, enabled) for k, item in enumerate(self.array(data, "objects"))
        )
        self.unique(
            [obj.name for obj in objects],
            "objects[{}].name",
            lambda name, first: f"{name!r} is already the name of objects[{first}]; names are unique",
        )
        return Scene(camera, light_model, lights, objects, self.source)

    def unique(self, values: list, key: str, message) -> dict:
        """Each value's first position, failing at `key` (formatted with the position) with
        `message(value, first position)` on a value given twice."""
        first: dict = {}
        for k, value in enumerate(values):
            if value in first:
                self.fail(key.format(k), message(value, first[value]))
            first[value] = k
        return first

    def camera(self, t: dict) -> Camera:
        t = {**keys.CAMERA_DEFAULTS, **t}
        eye = self.floats(t["eye"], "camera.eye", 3)
        center = self.floats(t["center"], "camera.center", 3)
        up = self.floats(t["up"], "camera.up", 3)
        forward = center - eye
        if not np.linalg.norm(forward):  # zero, or too short to normalise
            self.fail("camera.center", "equals camera.eye; gluLookAt needs a direction to look in")
        if not np.linalg.norm(np.cross(forward / np.linalg.norm(forward), up)):
            self.fail("camera.up", "is parallel to center - eye; gluLookAt needs an up vector off the line of sight")
        fovy = self.number(t["fovy"], "camera.fovy", low=0.0, high=180.0, open_low=True, open_high=True)
        near = self.number(t["near"], "camera.near", low=0.0, open_low=True)
        far = self.number(t["far"], "camera.far", low=0.0, open_low=True)
        if far <= near:
            self.fail("camera.far", f"must be greater than camera.near ({near:g}); got {far:g}")
        width = self.integer(t["width"], "camera.width", 1, 65536)
        height = self.integer(t["height"], "camera.height", 1, 65536)
        if message := over(width * height, "pixels", "PHONGFIT_MAX_PIXELS"):
            self.fail("camera.width", f"{width}x{height} is {message}")
        aspect = self.number(t["aspect"], "camera.aspect", low=0.0, open_low=True) if "aspect" in t else width / height
        clear = self.colour(t["clear_color"], "camera.clear_color")
        exposure = self.number(t["exposure"], "camera.exposure", low=0.0)
        return Camera(eye, center, up, fovy, near, far, width, height, aspect, clear, exposure)

    def light_model(self, t: dict) -> LightModel:
        t = {**keys.LIGHT_MODEL_DEFAULTS, **t}
        return LightModel(
            ambient=self.colour(t["ambient"], "light_model.ambient"),
            local_viewer=self.boolean(t["local_viewer"], "light_model.local_viewer"),
            two_side=self.boolean(t["two_side"], "light_model.two_side"),
            specular=self.choice(t["specular"], "light_model.specular", keys.SPECULAR_MODELS),
        )

    def light(self, item: Any, key: str, position_in_list: int) -> Light:
        t = self.table(item, key, keys.LIGHT_KEYS)
        index = self.integer(t.get("index", position_in_list), f"{key}.index", 0, 7)
        t = {**keys.LIGHT_DEFAULTS, **keys.light_colours(index), **t}
        position = self.floats(t["position"], f"{key}.position", 4)
        w = position[3]
        if w != 0 and (abs(w) < 1 / MAX_MAGNITUDE or np.abs(position[:3] / w).max() > MAX_MAGNITUDE):
            self.fail(
                f"{key}.position",
                f"the point xyz/w is beyond {MAX_MAGNITUDE:g} (w = {w:g}); give w = 0 for a light at infinity",
            )
        cutoff = self.number(t["spot_cutoff"], f"{key}.spot_cutoff")
        if not (0.0 <= cutoff <= 90.0 or cutoff == 180.0):
            self.fail(f"{key}.spot_cutoff", f"must be in [0, 90] or exactly 180; got {cutoff:g}")
        spot_direction = self.floats(t["spot_direction"], f"{key}.spot_direction", 3)
        if cutoff != 180.0 and not np.any(spot_direction):
            self.fail(f"{key}.spot_direction", "is the zero vector; a spot light needs a direction")

        def attenuation(name):
            return np.float64(self.number(t[name], f"{key}.{name}", low=0.0))

        return Light(
            position=position[:3],
            **{name: self.colour(t[name], f"{key}.{name}") for name in keys.LIGHT_COLOURS},
            spot_direction=spot_direction,
            spot_cutoff=np.float64(cutoff),
            spot_exponent=np.float64(self.number(t["spot_exponent"], f"{key}.spot_exponent", 0.0, 128.0)),
            **{name: attenuation(name) for name in keys.ATTENUATIONS},
            model_matrix=self.matrix(t.get("model_matrix", np.eye(4).tolist()), f"{key}.model_matrix"),
            index=index,
            frame=self.choice(t["frame"], f"{key}.frame", keys.FRAMES),
            enabled=self.boolean(t["enabled"], f"{key}.enabled"),
            w=w,
        )

    def object(self, item: Any, key: str, k: int, defined: dict[int, int], enabled: tuple[int, ...]) -> SceneObject:
        t = self.table(item, key, keys.OBJECT_KEYS)
        name = t.get("name", f"object{k}")
        if not isinstance(name, str) or not name or name.isdigit() or "." in name:
            self.fail(f"{key}.name", f"must be a non-empty string, not all digits and without '.'; got {name!r}")
        if "mesh" not in t:
            self.fail(f"{key}.mesh", "is required: a primitive table, a mesh file or inline arrays")
        lights = enabled
        if "lights" in t:
            lights = tuple(
                self.integer(i, f"{key}.lights[{j}]", 0, 7)
                for j, i in enumerate(self.list(t["lights"], f"{key}.lights"))
            )
            for j, i in enumerate(lights):
                if i not in defined:
                    self.fail(
                        f"{key}.lights[{j}]", f"GL_LIGHT{i} is not in [[lights]] (defined: {sorted(defined) or 'none'})"
                    )
            if len(set(lights)) != len(lights):
                self.fail(f"{key}.lights", f"lists a light twice: {list(lights)}")
        t = {**keys.OBJECT_DEFAULTS, **t}
        normalize = t["normalize"]
        if normalize != "rescale" and not isinstance(normalize, bool):
            self.fail(f"{key}.normalize", f'must be true, false or "rescale"; got {normalize!r}')
        material = self.material(t.get("material", {}), f"{key}.material", keys.MATERIAL_DEFAULTS)
        back, back_keys = material, ()
        if "back_material" in t:
            front_values = {n: getattr(material, n) for n in keys.MATERIAL_DEFAULTS}
            back = self.material(t["back_material"], f"{key}.back_material", front_values)
            given = set(t["back_material"]) | (
                {"ambient", "diffuse"} if "ambient_and_diffuse" in t["back_material"] else set()
            )
            back_keys = tuple(n for n in keys.MATERIAL_DEFAULTS if n in given)
        mesh = self.mesh(t["mesh"], f"{key}.mesh")
        return SceneObject(
            name=name,
            mesh=mesh,
            mesh_source=str(self.base / t["mesh"]) if isinstance(t["mesh"], str) else t["mesh"],
            model_matrix=self.matrix(t.get("model_matrix", np.eye(4).tolist()), f"{key}.model_matrix"),
            lights=lights,
            normalize=normalize,
            shade_model=self.choice(t["shade_model"], f"{key}.shade_model", keys.SHADE_MODELS),
            lighting=self.choice(t["lighting"], f"{key}.lighting", keys.LIGHTING_MODES),
            material=material,
            back_material=back,
            back_keys=back_keys,
            **self.color_material(t, key, mesh),
        )

    def color_material(self, t: dict, key: str, mesh: Mesh) -> dict:
        """glColorMaterial's mode (None: GL_COLOR_MATERIAL off) and face; a mode needs colours."""
        face = self.choice(t["color_material_face"], f"{key}.color_material_face", keys.COLOR_MATERIAL_FACES)
        mode = t.get("color_material")
        if mode is not None:
            mode = self.choice(mode, f"{key}.color_material", keys.COLOR_MATERIAL_MODES)
            if mesh.colors is None:
                self.fail(
                    f"{key}.color_material",
                    "the mesh has no vertex colours; give mesh.colors, or a mesh file with vertex colours",
                )
        return {"color_material": mode, "color_material_face": face}

    def material(self, item: Any, key: str, defaults: Mapping[str, Any]) -> Material:
        """glMaterial on GL_FRONT_AND_BACK (or GL_BACK over it): keys left out keep `defaults`."""
        t = self.table(item, key, keys.MATERIAL_KEYS)
        values = dict(defaults)
        if "ambient_and_diffuse" in t:
            for name in ("ambient", "diffuse"):
                if name in t:
                    self.fail(f"{key}.{name}", "given together with ambient_and_diffuse; give one or the other")
            values["ambient"] = values["diffuse"] = t["ambient_and_diffuse"]
            names = {"ambient": "ambient_and_diffuse", "diffuse": "ambient_and_diffuse"}
        else:
            names = {}
        values.update({n: t[n] for n in keys.MATERIAL_DEFAULTS if n in t})
        colour = {n: self.colour(values[n], f"{key}.{names.get(n, n)}") for n in keys.MATERIAL_COLOURS}
        shininess = self.number(values["shininess"], f"{key}.shininess", 0.0, 128.0)
        return Material(**colour, shininess=np.float64(shininess))

    def mesh(self, item: Any, key: str) -> Mesh:
        """A mesh file, a primitive table or inline arrays; a table's `colors` set the vertex
        colours (a file's come from the file)."""
        if isinstance(item, str):
            return self.mesh_file(item, key)
        t = self.table(item, key, None)
        mesh = self.primitive(t, key) if "primitive" in t else self.inline_mesh(t, key)
        if "colors" not in t:
            return mesh
        return dataclasses.replace(mesh, colors=self.colors(t["colors"], f"{key}.colors", len(mesh.vertices)))

    def mesh_file(self, name: str, key: str) -> Mesh:
        path = self.base / name
        if path.suffix.lower() not in MESH_FORMATS:
            self.fail(key, f"mesh file {str(path)!r}: not a mesh format read here; use {', '.join(MESH_FORMATS)}")
        if not path.is_file():
            self.fail(key, f"mesh file {str(path)!r} does not exist")
        try:
            mesh = load_mesh_file(path)
        except Exception as error:  # trimesh raises many kinds of error on a bad file
            self.fail(key, f"cannot read mesh file {str(path)!r} ({error})")
        return self.checked_mesh(mesh, key, f"mesh file {str(path)!r}")

    def primitive(self, t: dict, key: str) -> Mesh:
        name = self.choice(t["primitive"], f"{key}.primitive", tuple(PRIMITIVES))
        defaults, build, size = PRIMITIVES[name]
        self.table(t, key, ("primitive", *defaults, "colors"))
        params = {}
        for p, default in defaults.items():
            value = t.get(p, default)
            if isinstance(default, int):
                counts = _PRIMITIVE_COUNTS.get((name, p)) or _PRIMITIVE_COUNTS[p]
                params[p] = self.integer(value, f"{key}.{p}", *counts)
            elif isinstance(default, float):
                params[p] = self.number(value, f"{key}.{p}", low=0.0, open_low=True)
            else:
                params[p] = self.floats(value, f"{key}.{p}", len(default), positive=True)
        self.within_caps(key, *size(params), f"this {name}")  # before it is built
        return self.checked_mesh(build(params), key)

    def inline_mesh(self, t: dict, key: str) -> Mesh:
        self.table(t, key, ("vertices", "normals", "faces", "colors"))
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
            normals = vertex_normals(vertices, faces)
        return self.checked_mesh(Mesh(vertices, normals, faces), key)

    def within_caps(self, key: str, vertices: int, faces: int, what: str) -> None:
        for count, kind, variable in (
            (vertices, "vertices", "PHONGFIT_MAX_VERTICES"),
            (faces, "faces", "PHONGFIT_MAX_FACES"),
        ):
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
