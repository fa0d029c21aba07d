"""The candidate groups of values a change may lie in, the pairs of them, and the union of their
unknowns that one compiled program solves them over."""

import dataclasses
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from .._fit import FRAMES
from .._params import Parameter, resolve
from .._scene import Scene, keys
from .._transforms import NonNegative, UnitVector

SMALL = 100  # groups of up to this many unknowns are solved in one batch, the larger in another


@dataclasses.dataclass(frozen=True)
class Group:
    name: str
    paths: tuple[str, ...]
    frames: tuple[int, ...] = ()  # a frame group: these GL lights' frames flipped, with no unknowns
    parts: tuple[str, ...] = ()  # a pair's two groups


def pairs(ranked: Sequence[Group], first: int, order: Sequence[Group]) -> list[Group]:
    """The pairs of the `ranked` groups with at least one of the `first` in them, each named and
    laid out in `order`: as many for every ranking, so that pairs have one structure."""
    out = []
    for i, one in enumerate(ranked[:first]):
        for other in ranked[i + 1 :]:
            a, b = sorted((one, other), key=order.index)
            out.append(Group(f"{a.name} + {b.name}", a.paths + b.paths, a.frames + b.frames, (a.name, b.name)))
    return out


def candidate_groups(scene: Scene) -> list[Group]:
    """Per light: its position, colours, attenuation (positional lights), spot direction and
    exponent (spots; the cutoff changes the image only in steps and is left to `fit`) and its
    frame; per object: its material colours and its shininess (and the back material's under
    two-sided lighting when a back value is set); the light model's ambient."""
    groups = []
    for light in scene.lights:
        at = f"lights.{light.index}"
        groups.append(Group(f"{at} position", (f"{at}.position",)))
        groups.append(Group(f"{at} colours", tuple(f"{at}.{c}" for c in keys.LIGHT_COLOURS)))
        if not light.directional:
            groups.append(Group(f"{at} attenuation", tuple(f"{at}.{k}" for k in keys.ATTENUATIONS)))
        if light.spot:
            groups.append(Group(f"{at} spot", (f"{at}.spot_direction", f"{at}.spot_exponent")))
        if _frame_start(scene, light.index) is not None:
            groups.append(Group(f"{at} frame", (), frames=(light.index,)))
    for obj in scene.objects:
        sides = ["material"] + (["back_material"] if scene.light_model.two_side and obj.back_keys else [])
        for side in sides:
            at = f"objects.{obj.name}" + ("" if side == "material" else " back_material")
            base = f"objects.{obj.name}.{side}"
            groups.append(Group(f"{at} colours", tuple(f"{base}.{c}" for c in keys.MATERIAL_COLOURS)))
            groups.append(Group(f"{at} shininess", (f"{base}.shininess",)))
    groups.append(Group("light_model ambient", ("light_model.ambient",)))
    return groups


def _frame_start(scene: Scene, index: int) -> dict[str, np.ndarray] | None:
    """The position (and spot direction), in the light's own frame, that show the same image as
    the light's numbers read in the other frame (GL_POSITION set on the other side of gluLookAt),
    or None where a direction leaves the hemisphere its chart covers (`UnitVector`)."""
    k = scene.light_position(index)
    light = scene.lights[k]
    other = FRAMES[1 - FRAMES.index(light.frame)]
    flipped = dataclasses.replace(
        scene, lights=(*scene.lights[:k], dataclasses.replace(light, frame=other), *scene.lights[k + 1 :])
    )
    same = flipped.with_light_frame(index, light.frame).lights[k]
    at = f"lights.{index}"
    values = {f"{at}.position": np.asarray(same.position, np.float64)}  # xyz, in the light's own w
    turned = [(values[f"{at}.position"], light.position)] if light.directional else []
    if light.spot:
        values[f"{at}.spot_direction"] = np.asarray(same.spot_direction, np.float64)
        turned.append((values[f"{at}.spot_direction"], light.spot_direction))
    if any(np.dot(a, UnitVector.about(b).basis[0]) <= 0.2 * np.linalg.norm(a) for a, b in turned):
        return None
    return values


def _canonical(p: Parameter) -> Parameter:
    """The parameter with its scale taken to a power of two, so that scenes whose values differ
    only a little share one compiled program: fit's attenuation scales are the light's distance
    d to the powers 0, −1, −2, here 2^⌈log₂ d⌉ to them, as for positions."""
    t = p.transform
    if isinstance(t, NonNegative) and p.target.key in keys.ATTENUATIONS:
        power = keys.ATTENUATIONS.index(p.target.key)
        if power:
            bucket = 2.0 ** np.ceil(np.log2(t.scale ** (-1.0 / power)) - 1e-9)
            return dataclasses.replace(p, transform=NonNegative(float(bucket**-power), t.shape))
    return p


def _unit(p: Parameter, value: np.ndarray) -> np.ndarray:
    """Directions (spot directions, directional lights' positions) as the unit vectors a fit sees."""
    return value / np.linalg.norm(value) if isinstance(p.transform, UnitVector) else value


@dataclasses.dataclass(frozen=True)
class Layout:
    """The union of the unknowns of all candidate groups: its parameters, each path's offset into
    z and into the flattened values, the scene's values, the frame groups' starts (by light), and
    the groups solved (small ones first) with their sizes. Pairs take the union of all the
    candidates, not of their own groups, so that every choice of pairs has one structure."""

    groups: list[Group]
    sizes: list[int]
    parameters: tuple[Parameter, ...]
    offsets: dict[str, int]
    components: dict[str, int]
    before: dict[str, np.ndarray]
    frames: dict[int, dict[str, np.ndarray]]

    @classmethod
    def of(cls, scene: Scene, groups: list[Group], candidates: list[Group]) -> "Layout":
        frames = {i: _frame_start(scene, i) for g in candidates for i in g.frames}
        union = [*(p for g in candidates for p in g.paths), *(p for v in frames.values() for p in v)]
        union = list(dict.fromkeys(union))
        parameters = tuple(_canonical(resolve(scene, path)) for path in union)
        before = {p.path: _unit(p, np.asarray(p.get(scene.lighting), np.float64)) for p in parameters}
        offsets = dict(zip(union, np.cumsum([0] + [p.transform.size for p in parameters]).tolist()))
        components = dict(zip(union, np.cumsum([0] + [np.size(before[path]) for path in union]).tolist()))
        size = {p.path: p.transform.size for p in parameters}
        sizes = [sum(size[path] for path in g.paths) for g in groups]
        order = sorted(range(len(groups)), key=lambda i: (sizes[i] > SMALL, i))
        groups, sizes = [groups[i] for i in order], [sizes[i] for i in order]
        return cls(groups, sizes, parameters, offsets, components, before, frames)

    def parameter(self, path: str) -> Parameter:
        return self.parameters[list(self.offsets).index(path)]

    def decoded(self, path: str, z) -> np.ndarray:
        p, start = self.parameter(path), self.offsets[path]
        return np.asarray(p.transform.decode(jnp.asarray(z[start : start + p.transform.size])), np.float64)

    def stderr(self, path: str, variances) -> np.ndarray:
        start, shape = self.components[path], np.shape(self.before[path])
        return np.sqrt(np.maximum(variances[start : start + int(np.prod(shape))], 0.0)).reshape(shape)

    def bounds(self, path: str) -> tuple[float, float] | None:
        """The value's (low, high) bounds in GL, or None (positions, directions)."""
        return self.parameter(path).transform.bounds
