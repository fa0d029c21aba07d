"""The lab's controls, made from the scene file's own vocabulary (`_scene.keys`): one per GL
value, named as GL names it, with GL's valid range, and the edit each makes to the scene's file
data. The page only builds widgets from this description."""

import copy
import math

from ..._scene import Scene, keys, scene_to_dict

# a slider's span where GL's range is open; a number box beside it takes any value
COLOUR = {"kind": "colour", "min": 0.0, "max": 1.0}
EXPONENT = {"kind": "number", "min": 0.0, "max": 128.0, "step": 1.0}
CUTOFF = {"kind": "number", "min": 0.0, "max": 90.0, "special": 180.0, "step": 1.0}  # [0, 90] or exactly 180
NORMALIZE = (False, True, "rescale")
GL_NORMALIZE = ("off", "GL_NORMALIZE", "GL_RESCALE_NORMAL")
COLOR_MATERIAL_OFF = "off"  # the mode control's choice that leaves the key out
ATTENUATION_SPAN = {"constant_attenuation": 2.0, "linear_attenuation": 1.0, "quadratic_attenuation": 0.1}


def _control(path: str, gl: str, value, geometry: bool = False, free: str | None = None, **widget) -> dict:
    """`geometry`: the value changes what `prepare` traces (a new Renderer); `free`: the path a
    fit or the sensitivity names the value by. A slider's `step` (one arrow key) is a round
    hundredth of its span unless given: 0.01 for a colour, 0.1 for a position within ±10."""
    if "min" in widget and "step" not in widget and widget.get("kind") != "integer":
        widget["step"] = 10.0 ** math.floor(math.log10((widget["max"] - widget["min"]) / 100))
    return {"path": path, "gl": gl, "value": value, "geometry": geometry, "free": free, **widget}


def describe(scene: Scene) -> list[dict]:
    """The controls of every GL value of `scene`, in groups: the light model, the camera, each
    light, each object (a light's and an object's group with the request that removes it). Each
    control's `path` is where `edit` writes it."""
    data = scene_to_dict(scene)
    model = data["light_model"]
    groups = [
        {
            "title": "glLightModel",
            "controls": [
                _control(
                    "light_model.ambient",
                    "GL_LIGHT_MODEL_AMBIENT",
                    model["ambient"],
                    free="light_model.ambient",
                    **COLOUR,
                ),
                _control("light_model.local_viewer", "GL_LIGHT_MODEL_LOCAL_VIEWER", model["local_viewer"], kind="bool"),
                _control("light_model.two_side", "GL_LIGHT_MODEL_TWO_SIDE", model["two_side"], True, kind="bool"),
                _control(
                    "light_model.specular",
                    "specular term",
                    model["specular"],
                    kind="choice",
                    options=list(keys.SPECULAR_MODELS),
                    labels=["Blinn (GL's half vector)", "Phong (the lecture's mirror vector)"],
                ),
            ],
        }
    ]
    groups.append({"title": "gluLookAt, gluPerspective", "controls": _camera_controls(data["camera"])})
    for k, light in enumerate(data["lights"]):
        remove = {"op": "remove_light", "light": light["index"]}
        groups.append({"title": f"GL_LIGHT{light['index']}", "controls": _light_controls(k, light), "remove": remove})
    for k, (obj, o) in enumerate(zip(data["objects"], scene.objects)):
        remove = {"op": "remove_object", "object": obj["name"]}
        groups.append({"title": f"object {obj['name']}", "controls": _object_controls(k, obj, o), "remove": remove})
    return groups


def _camera_controls(camera: dict) -> list[dict]:
    """The eye, the point looked at and the up vector (gluLookAt), and the field of view
    (gluPerspective's fovy): each changes what is traced (a new Renderer)."""
    scale = max(20.0, 2 * max(abs(x) for x in [*camera["eye"], *camera["center"]]))
    place = {"kind": "vector", "min": -scale, "max": scale, "names": "xyz"}
    return [
        _control("camera.eye", "gluLookAt eye", camera["eye"], True, **place),
        _control("camera.center", "gluLookAt center", camera["center"], True, **place),
        _control("camera.up", "gluLookAt up", camera["up"], True, kind="vector", min=-1.0, max=1.0, names="xyz"),
        _control(
            "camera.fovy", "gluPerspective fovy", camera["fovy"], True, kind="number", min=1.0, max=179.0, step=1.0
        ),
    ]


def _light_controls(k: int, light: dict) -> list[dict]:
    at, name = f"lights.{k}", f"lights.{light['index']}"
    scale = max(10.0, 2 * max(abs(x) for x in light["position"][:3]))
    controls = [
        _control(f"{at}.enabled", f"glEnable(GL_LIGHT{light['index']})", light["enabled"], kind="bool"),
        _control(
            f"{at}.frame",
            "set under",
            light["frame"],
            kind="choice",
            options=list(keys.FRAMES),
            labels=["the identity (eye frame: moves with the viewer)", "gluLookAt (world frame: turns with the scene)"],
        ),
        _control(
            f"{at}.position",
            "GL_POSITION",
            light["position"],
            free=f"{name}.position",
            kind="vector",
            min=-scale,
            max=scale,
            names="xyzw",
        ),
    ]
    controls += [
        _control(f"{at}.{c}", keys.GL_LIGHT[c], light[c], free=f"{name}.{c}", **COLOUR) for c in keys.LIGHT_COLOURS
    ]
    controls += [
        _control(
            f"{at}.{a}",
            keys.GL_LIGHT[a],
            light[a],
            free=f"{name}.{a}",
            kind="number",
            min=0.0,
            max=max(ATTENUATION_SPAN[a], 2 * light[a]),
        )
        for a in keys.ATTENUATIONS
    ]
    controls += [
        _control(
            f"{at}.spot_direction",
            "GL_SPOT_DIRECTION",
            light["spot_direction"],
            free=f"{name}.spot_direction",
            kind="vector",
            min=-1.0,
            max=1.0,
            names="xyz",
        ),
        _control(f"{at}.spot_cutoff", "GL_SPOT_CUTOFF", light["spot_cutoff"], free=f"{name}.spot_cutoff", **CUTOFF),
        _control(
            f"{at}.spot_exponent", "GL_SPOT_EXPONENT", light["spot_exponent"], free=f"{name}.spot_exponent", **EXPONENT
        ),
    ]
    return controls


def _object_controls(k: int, obj: dict, o) -> list[dict]:
    at = f"objects.{k}"
    controls = [
        _control(
            f"{at}.normalize",
            "glEnable",
            GL_NORMALIZE[NORMALIZE.index(obj["normalize"])],
            True,
            kind="choice",
            options=list(GL_NORMALIZE),
        ),
        _control(
            f"{at}.shade_model",
            "glShadeModel",
            obj["shade_model"],
            True,
            kind="choice",
            options=list(keys.SHADE_MODELS),
            labels=["GL_SMOOTH", "GL_FLAT"],
        ),
        _control(
            f"{at}.lighting",
            "lit",
            obj["lighting"],
            True,
            kind="choice",
            options=list(keys.LIGHTING_MODES),
            labels=["per vertex (GL's)", "per pixel"],
        ),
    ]
    if o.mesh.colors is not None:
        controls += _color_material_controls(at, obj)
    if isinstance(obj["mesh"], dict) and "strips" in obj["mesh"]:
        controls.append(
            _control(
                f"{at}.mesh.strips", "drawCylinder strips", obj["mesh"]["strips"], True, kind="integer", min=3, max=64
            )
        )
    for side, material in (("material", o.material), ("back_material", o.back_material)):
        controls += _material_controls(f"{at}.{side}", f"objects.{obj['name']}.{side}", keys.GL_SIDE[side], material)
    return controls


def _color_material_controls(at: str, obj: dict) -> list[dict]:
    """glColorMaterial's mode (or GL_COLOR_MATERIAL off: the colours do not reach the lighting)
    and face, for a mesh with vertex colours."""
    modes = [COLOR_MATERIAL_OFF, *keys.COLOR_MATERIAL_MODES]
    return [
        _control(
            f"{at}.color_material",
            "glColorMaterial mode",
            obj.get("color_material", COLOR_MATERIAL_OFF),
            kind="choice",
            options=modes,
            labels=["glDisable(GL_COLOR_MATERIAL)", *(keys.GL_MATERIAL[m] for m in keys.COLOR_MATERIAL_MODES)],
        ),
        _control(
            f"{at}.color_material_face",
            "glColorMaterial face",
            obj.get("color_material_face", keys.OBJECT_DEFAULTS["color_material_face"]),
            kind="choice",
            options=list(keys.COLOR_MATERIAL_FACES),
            labels=[keys.GL_FACE[f] for f in keys.COLOR_MATERIAL_FACES],
        ),
    ]


def _material_controls(at: str, free: str, gl_side: str, material) -> list[dict]:
    """One side's glMaterial controls: `at` its path in the scene, `free` its path to fit."""
    values = {n: getattr(material, n).tolist() for n in keys.MATERIAL_VALUES}
    return [
        _control(
            f"{at}.ambient_and_diffuse",
            f"{gl_side} GL_AMBIENT_AND_DIFFUSE",
            values["diffuse"],
            sets=[f"{at}.ambient", f"{at}.diffuse"],  # the widgets showing what it sets
            **COLOUR,
        ),
        *(
            _control(f"{at}.{c}", f"{gl_side} {keys.GL_MATERIAL[c]}", values[c], free=f"{free}.{c}", **COLOUR)
            for c in keys.MATERIAL_COLOURS
        ),
        _control(
            f"{at}.shininess", f"{gl_side} GL_SHININESS", values["shininess"], free=f"{free}.shininess", **EXPONENT
        ),
    ]


def paths(scene: Scene) -> dict[str, dict]:
    """Every control of `scene` by its path."""
    return {c["path"]: c for group in describe(scene) for c in group["controls"]}


def edit(data: dict, path: str, value) -> dict:
    """A copy of the scene's file data with the value at `path` (a control's) set to `value`, as
    the file would give it: GL_AMBIENT_AND_DIFFUSE sets both colours, a back material key is
    added to the object's back_material table, the normalize choice is written as the file's
    true, false or "rescale", the colour material's "off" as the key left out."""
    data = copy.deepcopy(data)
    section, *rest = path.split(".")
    if section in ("light_model", "camera"):
        data[section][rest[0]] = value
        return data
    table = data[section][int(rest[0])]
    if rest[1] in keys.SIDES:
        side = table.setdefault(rest[1], {})
        names = ("ambient", "diffuse") if rest[2] == "ambient_and_diffuse" else (rest[2],)
        side.update(dict.fromkeys(names, value))
    elif rest[1] == "mesh":
        table["mesh"] = {**table["mesh"], rest[2]: value}
    elif rest[1] == "color_material" and value == COLOR_MATERIAL_OFF:
        table.pop("color_material", None)
    elif rest[1] == "normalize":
        table["normalize"] = NORMALIZE[GL_NORMALIZE.index(value)] if value in GL_NORMALIZE else value
    else:
        table[rest[1]] = value
    return data
