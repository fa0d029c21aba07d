"""A change of values as the GL calls that make it, each value written as a person would."""

import numpy as np

from .._params import parse
from .._scene import Scene, keys

NEAR_BOUND = 2.0  # a fitted value within this many standard errors of a bound (or of the scene's) is written as it


def written(value, stderr, bounds: tuple[float, float] | None, was=None) -> np.ndarray:
    """The value as a person writes it: the bound where it lies within `NEAR_BOUND` standard
    errors of one, else the scene's value `was` where it lies as near that (a move the image
    cannot tell from none, as an ambient colour's that an emission stands in for), else rounded
    to its standard error's leading digit (never past its own)."""
    v, s = np.asarray(value, np.float64), np.asarray(stderr, np.float64)
    known = np.isfinite(s) & (s > 0)
    digits = -np.floor(np.log10(np.where(known, s, 1.0)))
    digits = np.where(v != 0, np.maximum(digits, -np.floor(np.log10(np.abs(np.where(v != 0, v, 1.0))))), digits)
    out = np.where(known, [np.round(x, int(d)) for x, d in zip(v.ravel(), digits.ravel())], v.ravel()).reshape(v.shape)
    noise = NEAR_BOUND * np.where(np.isnan(s), 0.0, s)
    if was is not None:
        out = np.where(np.abs(v - was) <= noise, was, out)
    if bounds is None:
        return out
    nearer = np.where(v - bounds[0] <= bounds[1] - v, bounds[0], bounds[1])
    return np.where(np.abs(v - nearer) <= noise, nearer, out)


def gl_numbers(values) -> str:
    """Numbers as GL calls take them: one as it is, several as {a, b, c}, each to 4 significant digits."""
    values = np.atleast_1d(np.asarray(values, np.float64))
    text = ", ".join(f"{v:.4g}" for v in values)
    return text if values.size == 1 else "{" + text + "}"


def gl_calls(scene: Scene, values: dict, before: dict) -> list[str]:
    """The GL calls that make the change to `values`, each with the scene's value as a comment
    (a material's after the name of the object it is set for, as GL's material calls name none);
    values that did not move are left out."""
    calls = []
    for path, value in values.items():
        target, was = parse(scene, path), before[path]
        if target.is_frame:
            calls.append(_frame_call(target.index, value, was))
        elif _moved(value, was):
            calls.append(_value_call(scene, target, value, was))
    return calls


def _moved(value: np.ndarray, was: np.ndarray) -> bool:
    """Whether a fitted value differs from the scene's by more than 2% of its size (or of 0.25,
    an eighth-bit-step-scale floor for colours near zero): smaller moves are the fit's noise."""
    return float(np.max(np.abs(value - was))) > 0.02 * max(float(np.max(np.abs(was))), 0.25)


def _frame_call(index: int, frame: str, was: str) -> str:
    where = (
        "in display(), after gluLookAt (world frame: fixed in the scene)"
        if frame == "world"
        else "under an identity modelview, as in init() (eye frame: moves with the viewer)"
    )
    return f"glLightfv(GL_LIGHT{index}, GL_POSITION, ...);  // set {where}; was the {was} frame"


def _value_call(scene: Scene, target, value, was) -> str:
    if target.kind == "light_model":
        alpha = scene.light_model.ambient[3]
        return (
            f"glLightModelfv(GL_LIGHT_MODEL_AMBIENT, {gl_numbers([*value, alpha])});"
            f"  // was {gl_numbers([*was, alpha])}"
        )
    if target.kind == "light":
        light, key = scene.light(target.index), target.key
        tail = (
            [light.w]
            if key == "position"
            else []
            if key == "spot_direction" or np.ndim(value) == 0
            else [getattr(light, key)[3]]
        )
        suffix = "fv" if np.ndim(value) else "f"
        return (
            f"glLight{suffix}(GL_LIGHT{light.index}, {keys.GL_LIGHT[key]}, "
            f"{gl_numbers([*np.atleast_1d(value), *tail])});  // was {gl_numbers([*np.atleast_1d(was), *tail])}"
        )
    obj, side, key = scene.objects[target.index], keys.GL_SIDE[target.side], target.key
    if key == "shininess":
        return f"glMaterialf({side}, GL_SHININESS, {float(value):.4g});  // {obj.name}: was {float(was):.4g}"
    material = getattr(obj, target.side)
    alpha = getattr(material, "diffuse" if key == "ambient_and_diffuse" else key)[3]
    return (
        f"glMaterialfv({side}, {keys.GL_MATERIAL[key]}, {gl_numbers([*value, alpha])});"
        f"  // {obj.name}: was {gl_numbers([*was, alpha])}"
    )
