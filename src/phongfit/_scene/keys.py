"""The scene file's vocabulary: the keys of every table, GL's default for each (Table 2.10 of
the OpenGL 2.1 specification; the camera's are ours, GL has none) and the GL names the values
are set with."""

import numpy as np

from .._state import COLOR_MATERIAL_FACES as COLOR_MATERIAL_FACES, COLOR_MATERIAL_MODES as COLOR_MATERIAL_MODES

SECTIONS = ("camera", "light_model", "lights", "objects")

CAMERA_DEFAULTS = {
    "eye": (0.0, 0.0, 10.0),
    "center": (0.0, 0.0, 0.0),
    "up": (0.0, 1.0, 0.0),
    "fovy": 30.0,
    "near": 1.0,
    "far": 20.0,
    "width": 256,
    "height": 256,
    "clear_color": (0.0, 0.0, 0.0, 0.0),
    "exposure": 1.0,
}
CAMERA_KEYS = (
    "eye",
    "center",
    "up",
    "fovy",
    "near",
    "far",
    "width",
    "height",
    "aspect",
    "clear_color",
    "exposure",
)  # aspect: width / height

LIGHT_MODEL_DEFAULTS = {"ambient": (0.2, 0.2, 0.2, 1.0), "local_viewer": False, "two_side": False, "specular": "blinn"}
SPECULAR_MODELS = ("blinn", "phong")

FRAMES = ("eye", "world")
LIGHT_COLOURS = ("ambient", "diffuse", "specular")
ATTENUATIONS = ("constant_attenuation", "linear_attenuation", "quadratic_attenuation")
# a light's continuous values: what a fit may free, and what glLightf(v) sets
LIGHT_VALUES = ("position", *LIGHT_COLOURS, *ATTENUATIONS, "spot_direction", "spot_cutoff", "spot_exponent")
LIGHT_DEFAULTS = {
    "position": (0.0, 0.0, 1.0, 0.0),
    "spot_direction": (0.0, 0.0, -1.0),
    "spot_cutoff": 180.0,
    "spot_exponent": 0.0,
    "constant_attenuation": 1.0,
    "linear_attenuation": 0.0,
    "quadratic_attenuation": 0.0,
    "frame": "eye",
    "enabled": True,
}
LIGHT_KEYS = ("index", "frame", *LIGHT_VALUES, "enabled", "model_matrix")

MATERIAL_COLOURS = ("ambient", "diffuse", "specular", "emission")
MATERIAL_DEFAULTS = {
    "ambient": (0.2, 0.2, 0.2, 1.0),
    "diffuse": (0.8, 0.8, 0.8, 1.0),
    "specular": (0.0, 0.0, 0.0, 1.0),
    "emission": (0.0, 0.0, 0.0, 1.0),
    "shininess": 0.0,
}
MATERIAL_VALUES = tuple(MATERIAL_DEFAULTS)  # what a Material holds
MATERIAL_KEYS = ("ambient", "diffuse", "ambient_and_diffuse", "specular", "emission", "shininess")  # a file's table
SIDES = ("material", "back_material")

OBJECT_DEFAULTS = {
    "normalize": False,
    "shade_model": "smooth",
    "lighting": "vertex",
    "color_material_face": "front_and_back",
}
OBJECT_KEYS = ("name", "mesh", "model_matrix", "lights", *OBJECT_DEFAULTS, "color_material", *SIDES)
SHADE_MODELS = ("smooth", "flat")
LIGHTING_MODES = ("vertex", "pixel")

GL_LIGHT = {
    "position": "GL_POSITION",
    "ambient": "GL_AMBIENT",
    "diffuse": "GL_DIFFUSE",
    "specular": "GL_SPECULAR",
    "constant_attenuation": "GL_CONSTANT_ATTENUATION",
    "linear_attenuation": "GL_LINEAR_ATTENUATION",
    "quadratic_attenuation": "GL_QUADRATIC_ATTENUATION",
    "spot_direction": "GL_SPOT_DIRECTION",
    "spot_exponent": "GL_SPOT_EXPONENT",
    "spot_cutoff": "GL_SPOT_CUTOFF",
}
GL_MATERIAL = {
    "ambient": "GL_AMBIENT",
    "diffuse": "GL_DIFFUSE",
    "specular": "GL_SPECULAR",
    "emission": "GL_EMISSION",
    "shininess": "GL_SHININESS",
    "ambient_and_diffuse": "GL_AMBIENT_AND_DIFFUSE",
}
GL_SIDE = {"material": "GL_FRONT_AND_BACK", "back_material": "GL_BACK"}
GL_FACE = {"front_and_back": "GL_FRONT_AND_BACK", "front": "GL_FRONT", "back": "GL_BACK"}  # glColorMaterial's


def light_colours(index: int) -> dict[str, np.ndarray]:
    """Table 2.10: GL_LIGHT0 is white, lights 1–7 black; all have a black ambient."""
    bright = np.array([1.0, 1.0, 1.0, 1.0]) if index == 0 else np.array([0.0, 0.0, 0.0, 1.0])
    return {"ambient": np.array([0.0, 0.0, 0.0, 1.0]), "diffuse": bright, "specular": bright}
