"""One page session's state: the scene as the page has edited it, the trackball's rotation, the
prepared Renderer of what is shown, and the session's target and fit."""

import dataclasses
import threading

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._display import png_bytes
from ..._errors import SceneError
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
MAX_LIGHTS = 8  # GL_LIGHT0 to GL_LIGHT7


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
        self.watching = False  # whether the page shows the lights' markers
        self._drawn: Renderer | None = None  # the shown scene's, padded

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

    def add_light(self) -> None:
        """A point light in the eye frame, beside the viewer, white, with GL's lowest free index."""
        used = {light.index for light in self.scene.lights}
        free = [i for i in range(MAX_LIGHTS) if i not in used]
        if not free:
            raise SceneError(self.scene.source, "lights", f"all {MAX_LIGHTS} of GL's lights are in use")
        white = [1.0, 1.0, 1.0, 1.0]
        light = {"index": free[0], "position": [2.0, 2.0, 0.0, 1.0], "diffuse": white, "specular": white}

        def add(data):
            data["lights"].append(light)
            for obj in data["objects"]:
                if "lights" in obj:  # an object that lists the lights it is lit by: this one too
                    obj["lights"] = [*obj["lights"], free[0]]

        self._rebuilt(add)

    def remove_light(self, index: int) -> None:
        if self.scene.light_position(index) is None:
            raise KeyError(f"lights.{index}")

        def remove(data):
            data["lights"] = [light for light in data["lights"] if light["index"] != index]
            for obj in data["objects"]:
                if "lights" in obj:
                    obj["lights"] = [i for i in obj["lights"] if i != index]

        self._rebuilt(remove)

    def add_object(self, primitive: str = "sphere") -> None:
        """A unit `primitive` at the point the camera looks at, in GL's default material."""
        names = {o.name for o in self.scene.objects}
        name = next(f"{primitive}{k}" for k in range(1, len(names) + 2) if f"{primitive}{k}" not in names)
        placed = np.eye(4)
        placed[:3, 3] = self.scene.camera.center
        obj = {"name": name, "mesh": {"primitive": primitive}, "model_matrix": placed.tolist()}
        self._rebuilt(lambda data: data["objects"].append(obj))

    def remove_object(self, name: str) -> None:
        if name not in {o.name for o in self.scene.objects}:
            raise KeyError(f"objects.{name}")
        self._rebuilt(lambda data: data.update(objects=[o for o in data["objects"] if o["name"] != name]))

    def _rebuilt(self, change) -> None:
        """The scene with `change` made to its file data, checked as a file's; its controls anew."""
        data = scene_to_dict(self.scene)
        change(data)
        scene = load_scene(data)
        self.scene, self.controls, self._drawn = scene, controls.paths(scene), None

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

    def markers(self) -> list[dict]:
        """Where each enabled positional light in front of the eye projects in the shown image,
        as fractions of its width and height from the top left (outside [0, 1] where it is
        outside the view): {"light", "x", "y"}. A light behind the eye has no marker."""
        shown, found = self.shown, []
        view, projection = shown.camera.view_matrix(), shown.camera.projection_matrix()
        for light in shown.lights:
            if light.directional or not light.enabled:
                continue
            eye = _eye_position(light, view)
            clip = projection @ np.append(eye, 1.0)
            if eye[2] < 0 and clip[3] > 0:
                x, y = clip[:2] / clip[3]
                found.append({"light": light.index, "x": float((x + 1) / 2), "y": float((1 - y) / 2)})
        return found

    def drag_light(self, index: int, x: float, y: float) -> None:
        """Move GL light `index` to where the shown image's point (x, y) (fractions, from the top
        left) looks, at the light's depth in eye space, in the light's own frame."""
        shown = self.shown
        k = shown.light_position(index)
        if k is None or shown.lights[k].directional:
            raise KeyError(f"lights.{index}")
        light, view = shown.lights[k], shown.camera.view_matrix()
        depth = _eye_position(light, view)[2]
        inverse = np.linalg.inv(shown.camera.projection_matrix())
        ray = inverse @ np.array([2 * x - 1, 1 - 2 * y, -1.0, 1.0])
        eye = ray[:3] / ray[3] * (depth / (ray[2] / ray[3]))
        to_eye = (view if light.frame == "world" else np.eye(4)) @ np.asarray(light.model_matrix, np.float64)
        own = np.linalg.solve(to_eye, np.append(eye, 1.0))
        self.set(f"lights.{k}.position", [*(own[:3] / own[3] * light.w).tolist(), light.w])

    def reset_view(self) -> None:
        self.rotation = np.eye(4)
        self._drawn = None

    def frame(self) -> np.ndarray:
        """The shown scene's 8-bit image, (H, W, 4): its Renderer's with the current lighting,
        the Renderer prepared again only after a geometry change or a turn."""
        shown = self.shown
        if self._drawn is None:
            self._drawn = padded(prepare(shown))
        # the lighting's NumPy leaves go in as they are: jit makes them the arrays to_jax would
        return np.asarray(_frame(self._drawn, shown.lighting))

    def png(self) -> bytes:
        return png(self.frame())


@eqx.filter_jit
def _frame(renderer: Renderer, lighting) -> jax.Array:
    """What `to_8bit` makes of `renderer(lighting)`, for a `padded` renderer: its padding's pixel
    is past the image's end, so the scatter drops it."""
    height, width = renderer.shape
    image = (
        jnp.broadcast_to(renderer.clear(lighting), (height * width, 4))
        .at[renderer.pixel]
        .set(renderer.colours(lighting), mode="drop")
    )
    return jnp.round(255.0 * jnp.clip(image, 0.0, 1.0)).astype(jnp.uint8).reshape(height, width, 4)


def _eye_position(light, view: np.ndarray) -> np.ndarray:
    """A positional light's point in eye space (`Light.in_eye_space`, in NumPy)."""
    m = (view if light.frame == "world" else np.eye(4)) @ np.asarray(light.model_matrix, np.float64)
    point = m @ light.homogeneous
    return point[:3] / point[3]


def padded(renderer: Renderer) -> Renderer:
    """`renderer` with its covered pixels padded, with zero weights and a pixel past the image's
    end, to the next power of two (at most the image's size): a turn changes how many pixels are
    covered, and this keeps the compiled frame to a few shapes, not one per view. (An object lit
    per pixel has one shading point per covered pixel, so its turns still compile anew.)"""
    count = len(renderer.pixel)
    pixels = renderer.shape[0] * renderer.shape[1]
    size = min(pixels, 1 << max(count - 1, 1).bit_length())
    grown = [
        np.pad(np.asarray(x), [(0, size - count)] + [(0, 0)] * (np.ndim(x) - 1), constant_values=fill)
        for x, fill in ((renderer.pixel, pixels), (renderer.gather, 0), (renderer.weights, 0))
    ]
    return eqx.tree_at(lambda r: (r.pixel, r.gather, r.weights), renderer, tuple(to_jax(grown)))


def png(image: np.ndarray) -> bytes:
    """A frame (8-bit) or an image in [0, 1] as PNG bytes, compressed for speed: a frame is sent once."""
    return png_bytes(image, compress_level=1)
