"""The front door: per-vertex colours and images of a scene."""

import pathlib
from collections.abc import Mapping
from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Float

from ._display import Image
from ._image import prepare, vertex_points
from ._lighting import shade_objects
from ._scene import Scene, load_scene
from ._state import to_jax

SceneLike = Scene | str | pathlib.Path | Mapping[str, Any]


def _as_scene(scene: SceneLike) -> Scene:
    return scene if isinstance(scene, Scene) else load_scene(scene)


def shade_vertices(scene: SceneLike) -> list[tuple[Float[np.ndarray, "V 4"], Float[np.ndarray, "V 4"]]]:
    """Per object, in file order, the (front, back) RGBA colours GL computes at its vertices,
    clamped to [0, 1]; `back` is what two-sided lighting gives back faces (equal to `front`
    when two_side is false)."""
    scene = _as_scene(scene)
    shaded = eqx.filter_jit(shade_objects)(
        to_jax(scene.lighting),
        to_jax(scene.camera.view_matrix()),
        tuple(scene.light_slots(o) for o in scene.objects),
        to_jax(vertex_points(scene)),
    )
    return [(np.asarray(front), np.asarray(back)) for front, back in shaded]


def render(scene: SceneLike) -> Float[Image, "H W 4"]:
    """The scene's image.

    **Arguments:**

    - `scene`: a `Scene`, a scene file (.toml or .json) or a dict of the same structure.

    **Returns:**

    The (height, width, 4) RGBA image in [0, 1] as an `Image`: a NumPy array, row 0 at the top,
    that a notebook shows as its picture.
    """
    scene = _as_scene(scene)
    return np.asarray(eqx.filter_jit(prepare(scene))(to_jax(scene.lighting))).view(Image)
