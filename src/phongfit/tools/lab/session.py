"""One page session's state: the scene as the page has edited it, the trackball's rotation, the
prepared Renderer of what is shown, and the session's target and fit."""

import dataclasses
import io
import threading

import equinox as eqx
import numpy as np
import PIL.Image

from ... import _io
from ..._image import Renderer, prepare
from ..._scene import Scene, load_scene, scene_to_dict
from ..._state import to_jax
from . import controls


def turned(scene: Scene, rotation: np.ndarray) -> Scene:
    """The scene under a rotation applied after gluLookAt, as the lecture's CTrackball applies it
    (modelview = view · R · model): each object's model matrix and each world-frame light's
    placement turn; an eye-frame light, set under the identity, stays with the viewer."""
    objects = tuple(dataclasses.replace(o, model_matrix=rotation @ o.model_matrix) for o in scene.objects)
    lights = tuple(
        dataclasses.replace(light, model_matrix=rotation @ np.asarray(light.model_matrix))
        if light.frame == "world"
        else light
        for light in scene.lights
    )
    return dataclasses.replace(scene, objects=objects, lights=lights)


def rotation(axis: np.ndarray, radians: float) -> np.ndarray:
    """The 4x4 rotation by `radians` about the unit `axis` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(radians) * k + (1.0 - np.cos(radians)) * (k @ k)
    return m


TRACKBALL_DEGREES_PER_PIXEL = 0.5


class Session:
    """What one page shows and has asked for. `lock` serialises the page's requests on it."""

    def __init__(self, scene: Scene):
        self.scene = scene  # as the page has edited it, before the trackball
        self.rotation = np.eye(4)
        self.controls = controls.paths(scene)
        self.lock = threading.Lock()
        self.fit = None  # the session's running or finished fit
        self.target = None  # (H, W, 3) float target the fit and explain compare with
        self.hidden = None  # the hidden change, in words, told once it is fitted
        self._drawn: tuple[Renderer, Renderer] | None = None

    @property
    def shown(self) -> Scene:
        """The scene as the page shows it: the edited scene under the trackball."""
        return turned(self.scene, self.rotation)

    def set(self, path: str, value) -> None:
        """Set a control's value; a value GL refuses raises load_scene's SceneError and leaves the
        session as it was."""
        if path not in self.controls:
            raise KeyError(path)
        scene = load_scene(controls.edit(scene_to_dict(self.scene), path, value))
        if self.controls[path]["geometry"]:
            self._drawn = None
            self.controls = controls.paths(scene)
        self.scene = scene

    def turn(self, dx: float, dy: float) -> None:
        """Drag by (dx, dy) pixels (y down): turn about the axis at right angles to the drag in
        the screen's plane, by TRACKBALL_DEGREES_PER_PIXEL per pixel dragged."""
        length = float(np.hypot(dx, dy))
        if not length:
            return
        eye_axis = np.array([dy, dx, 0.0]) / length
        world_axis = self.scene.camera.view_matrix()[:3, :3].T @ eye_axis
        self.rotation = rotation(world_axis, np.radians(TRACKBALL_DEGREES_PER_PIXEL * length)) @ self.rotation
        self._drawn = None

    def reset_view(self) -> None:
        self.rotation = np.eye(4)
        self._drawn = None

    def image(self) -> np.ndarray:
        """The shown scene's image, (H, W, 4) in [0, 1]: its Renderer's colours with the current
        lighting, the Renderer prepared again only after a geometry change or a turn."""
        shown = self.shown
        if self._drawn is None:
            renderer = prepare(shown)
            self._drawn = renderer, padded(renderer)
        renderer, table = self._drawn
        # the lighting's NumPy leaves go in as they are: jit makes them the arrays to_jax would
        colours = np.asarray(_colours(table, shown.lighting))[: len(renderer.pixel)]
        height, width = renderer.shape
        image = np.broadcast_to(np.asarray(renderer.clear_color), (height * width, 4)).copy()
        image[np.asarray(renderer.pixel)] = colours
        return image.reshape(height, width, 4)

    def png(self) -> bytes:
        return png(self.image())


_colours = eqx.filter_jit(lambda renderer, lighting: renderer.colours(lighting))


def padded(renderer: Renderer) -> Renderer:
    """`renderer` with its covered pixels padded, with zero weights, to the next power of two (at
    most the image's size): a turn changes how many pixels are covered, and this keeps the
    compiled colours to a few shapes, not one per view. (An object lit per pixel has one shading
    point per covered pixel, so its turns still compile anew.)"""
    count = len(renderer.pixel)
    size = min(renderer.shape[0] * renderer.shape[1], 1 << max(count - 1, 1).bit_length())
    grown = [
        np.pad(np.asarray(x), [(0, size - count)] + [(0, 0)] * (np.ndim(x) - 1))
        for x in (renderer.pixel, renderer.gather, renderer.weights)
    ]
    return eqx.tree_at(lambda r: (r.pixel, r.gather, r.weights), renderer, tuple(to_jax(grown)))


def png(image: np.ndarray) -> bytes:
    """An image as an 8-bit PNG's bytes (round(255·c), as `write_image` writes them), compressed
    for speed: a frame is sent once."""
    buffer = io.BytesIO()
    PIL.Image.fromarray(_io.to_8bit(image)).save(buffer, "PNG", compress_level=1)
    return buffer.getvalue()
