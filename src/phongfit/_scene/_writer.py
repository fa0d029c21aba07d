"""Scenes back to files: the same format they are read in, every value written out."""

import json
import os
import pathlib

from .._errors import SceneError
from .._io import atomic_write_text
from .._plain import plain
from . import keys
from ._model import Scene


def scene_to_dict(scene: Scene, base: pathlib.Path | None = None) -> dict:
    """The scene as file data; mesh file paths relative to `base` where one is given."""
    c = scene.camera
    data = {
        "camera": {k: getattr(c, k) for k in keys.CAMERA_KEYS if k != "exposure" or c.exposure != 1},
        "light_model": {k: getattr(scene.light_model, k) for k in keys.LIGHT_MODEL_DEFAULTS},
        "lights": [
            {k: light.homogeneous if k == "position" else getattr(light, k) for k in keys.LIGHT_KEYS}
            for light in scene.lights
        ],
        "objects": [],
    }
    for o in scene.objects:
        mesh = o.mesh_source
        if isinstance(mesh, str) and base is not None:
            mesh = os.path.relpath(mesh, base)
        if isinstance(mesh, dict) and o.mesh.colors is not None:
            mesh = {**mesh, "colors": o.mesh.colors}  # as they are now: a fit may have changed them
        obj = {
            "name": o.name,
            "mesh": mesh,
            "model_matrix": o.model_matrix,
            "lights": list(o.lights),
            "normalize": o.normalize,
            "shade_model": o.shade_model,
            "lighting": o.lighting,
            "material": {k: getattr(o.material, k) for k in keys.MATERIAL_VALUES},
        }
        if o.color_material is not None:
            obj["color_material"] = o.color_material
        if o.color_material is not None or o.color_material_face != keys.OBJECT_DEFAULTS["color_material_face"]:
            obj["color_material_face"] = o.color_material_face
        if o.back_keys:
            obj["back_material"] = {k: getattr(o.back_material, k) for k in o.back_keys}
        data["objects"].append(obj)
    return plain(data)


def save_scene(scene: Scene, path: str | os.PathLike, force: bool = False) -> pathlib.Path:
    """Write `scene` as .toml or .json (by suffix), atomically; an existing file only with
    `force`."""
    path = pathlib.Path(path)
    data = scene_to_dict(scene, path.resolve().parent)
    if path.suffix.lower() == ".json":
        text = json.dumps(data, indent=2) + "\n"
    elif path.suffix.lower() == ".toml":
        text = to_toml(data)
    else:
        raise SceneError(str(path), "", "a scene file ends in .toml or .json")
    return atomic_write_text(path, text, force=force)


def to_toml(data: dict) -> str:
    """TOML laid out as a person writes a scene: one table per section, [[lights]] and
    [[objects]] arrays of tables, vectors and matrices inline. (tomli-w writes arrays of tables
    inline and every vector over several lines, so this small emitter is ours.)"""
    lines = []
    for section in ("camera", "light_model"):
        lines += [f"[{section}]", *_pairs(data[section]), ""]
    for light in data["lights"]:
        lines += ["[[lights]]", *_pairs(light), ""]
    for obj in data["objects"]:
        tables = {k: v for k, v in obj.items() if k in ("material", "back_material")}
        lines += ["[[objects]]", *_pairs({k: v for k, v in obj.items() if k not in tables})]
        for name, table in tables.items():
            lines += [f"[objects.{name}]", *_pairs(table)]
        lines.append("")
    return "\n".join(lines)


def _pairs(table: dict) -> list[str]:
    return [f"{key} = {_value(value)}" for key, value in table.items()]


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return "{ " + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + " }"
