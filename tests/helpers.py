"""What several test files share that is not a fixture: the one-vertex scene of the lighting
tests, the small sphere of the fits on a bound and of an occluded target, and the prefix of the
lines whose counts conftest's summary gathers."""

import phongfit

COUNTED = "counted: "  # a test's line "counted: LABEL: ..." is shown in the session's summary


def one_vertex_scene(
    *,
    vertex=(0.0, 0.0, 0.0),
    normal=(0.0, 0.0, 1.0),
    lights=(),
    material=None,
    light_model=None,
    camera=None,
    **obj,
):
    """A scene whose first object's vertex 0 is `vertex` with `normal` (object coordinates);
    the camera looks down −z from (0, 0, 10) unless given, so world = eye + (0, 0, −10)."""
    far = [[100.0, 0.0, 0.0], [0.0, 100.0, 0.0]]
    scene = {
        "camera": camera or {"eye": [0.0, 0.0, 10.0], "center": [0.0, 0.0, 0.0], "width": 8, "height": 8},
        "light_model": {"ambient": [0.0, 0.0, 0.0, 1.0], **(light_model or {})},
        "lights": list(lights),
        "objects": [
            {
                "mesh": {
                    "vertices": [list(vertex), *far],
                    "normals": [list(normal), [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
                    "faces": [[0, 1, 2]],
                },
                "material": material or {},
                **obj,
            }
        ],
    }
    return scene


def lit(scene, side=0):
    """RGBA at vertex 0 of object 0: front (side 0) or back (side 1)."""
    return phongfit.shade_vertices(scene)[0][side][0]


# A 64-pixel sphere under one light: the fits on a bound and those of an occluded target
BOUNDS_SPHERE = {
    "camera": {"eye": [0, 0, 8], "fovy": 30, "width": 64, "height": 64},
    "light_model": {"ambient": [0.2, 0.2, 0.2, 1]},
    "lights": [{"index": 0, "position": [3, 4, 10, 1]}],
    "objects": [
        {
            "name": "s",
            "mesh": {"primitive": "sphere", "radius": 1.5, "subdivisions": 3},
            "material": {
                "ambient": [0.3, 0.15, 0.1, 1],
                "diffuse": [0.5, 0.3, 0.2, 1],
                "specular": [0.3, 0.3, 0.3, 1],
                "shininess": 10.0,
            },
        }
    ],
}
