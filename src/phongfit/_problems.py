"""Fitting problems as data: views (scene files, optionally real targets), the free paths, the
hidden true values that synthesise targets, and the outcome the fit must reach."""

import dataclasses
import math
import pathlib
import tomllib
from typing import Any

import numpy as np

from ._errors import SceneError
from ._fit import FRAMES, LOSSES, SOLVERS, FitResult, fit, with_choices
from ._params import parametrize, resolve
from ._scene import Scene, default_scene, load_scene, with_camera

_KEYS = ("description", "free", "truth", "expect", "views", "fit")


@dataclasses.dataclass(frozen=True)
class FittingProblem:
    """`views`: the start scenes (and a target file each, or None to render one from `truth`);
    `expect["entangled"]`: the paths the fit must report as not determined — every other free
    path must be recovered (a stepwise value such as a spot cutoff: to the interval the image
    determines); `options`: keyword arguments for `fit`."""

    name: str
    description: str
    free: tuple[str, ...]
    truth: dict[str, np.ndarray]
    entangled: tuple[str, ...]
    views: tuple[tuple[Scene, pathlib.Path | None], ...]
    options: dict[str, Any]

    def targets(self, eight_bit: bool = False, noise: float = 0.0, seed: int = 0) -> list[np.ndarray]:
        """Each view's target: its file, or its render at the true values, with Gaussian noise of
        standard deviation `noise` and 8-bit rounding if asked."""
        rng = np.random.default_rng(seed)
        out = []
        for scene, target in self.views:
            if target is not None:
                out.append(target)
                continue
            choices = {k: v for k, v in self.truth.items() if isinstance(v, str)}
            true_scene = with_choices(scene, choices)
            values = {k: np.asarray(v, np.float32) for k, v in self.truth.items() if k not in choices}
            _, render_fn = parametrize(true_scene, list(values))
            image = np.asarray(render_fn(values))
            image = image + rng.normal(0.0, noise, image.shape) * (noise > 0)
            out.append(np.round(255 * np.clip(image, 0, 1)) / 255 if eight_bit else np.clip(image, 0, 1))
        return out

    def solve(self, **kw) -> FitResult:
        targets = self.targets(**{k: kw.pop(k) for k in ("eight_bit", "noise", "seed") if k in kw})
        return fit([s for s, _ in self.views], targets, list(self.free), **{**self.options, **kw})

    def check(self, result: FitResult, rtol: float = 1e-3) -> list[str]:
        """What the result gets wrong against the expected outcome (empty: all met)."""
        failures = []
        for path in self.free:
            if path in self.entangled:
                if not any(path in e for e in result.entangled):
                    failures.append(f"{path} should be reported as not determined")
                continue
            if isinstance(self.truth[path], str):
                if result.values[path] != self.truth[path]:
                    failures.append(f"{path}: chose {result.values[path]!r}, the truth is {self.truth[path]!r}")
                continue
            if path in result.intervals:
                low, high = result.intervals[path]
                if not low < float(self.truth[path]) <= high:
                    failures.append(f"{path}: the true {self.truth[path]} is outside the interval ({low:.4g}, {high:.4g}] found")
                continue
            truth, value = np.asarray(self.truth[path]), result.values[path]
            error = np.max(np.abs(value - truth)) / max(np.max(np.abs(truth)), 1e-12)
            if error > rtol:
                failures.append(f"{path}: fitted {value} vs true {truth} (relative error {error:.2e} > {rtol:g})")
        return failures


def is_problem_file(path: str | pathlib.Path) -> bool:
    path = pathlib.Path(path)
    if path.suffix.lower() != ".toml" or not path.is_file():
        return False
    try:
        return "free" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError, RecursionError):
        return False


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _whole(value, low: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


# [fit] key: (is it valid, what is valid)
_FIT_OPTIONS = {
    "solver": (lambda v: isinstance(v, str) and v in SOLVERS, f"one of {', '.join(SOLVERS)}"),
    "loss": (lambda v: isinstance(v, str) and v in LOSSES, f"one of {', '.join(LOSSES)}"),
    "loss_scale": (lambda v: _number(v) and v > 0, "a number > 0"),
    "rtol": (lambda v: _number(v) and v > 0, "a number > 0"),
    "atol": (lambda v: _number(v) and v > 0, "a number > 0"),
    "max_steps": (lambda v: _whole(v, 1), "a whole number >= 1"),
    "starts": (lambda v: _whole(v, 1), "a whole number >= 1"),
    "seed": (lambda v: _whole(v, 0), "a whole number >= 0"),
    "include_background": (lambda v: isinstance(v, bool), "true or false"),
}


def load_problem(path: str | pathlib.Path) -> FittingProblem:
    """A fitting problem file, every key checked (SceneError naming the file and the key); view
    scenes and targets resolve relative to it."""
    path = pathlib.Path(path)
    name = str(path)

    def fail(key: str, message: str):
        raise SceneError(name, key, message)

    def table(value, key: str) -> dict:
        if not isinstance(value, dict):
            fail(key, "must be a table")
        return value

    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as error:
        raise SceneError(name, "", f"cannot read the fitting problem ({error})") from None
    for key in data:
        if key not in _KEYS:
            fail(key, f"unknown key; valid keys: {', '.join(_KEYS)}")
    free = data.get("free")
    if not isinstance(free, list) or not free or not all(isinstance(p, str) for p in free):
        fail("free", "must be a non-empty array of parameter paths")
    truth = table(data.get("truth", {}), "truth")
    missing = [p for p in free if p not in truth]
    if missing:
        fail("truth", f"gives no true value for {', '.join(missing)}")
    views = data.get("views", [])
    if not isinstance(views, list) or not views:
        fail("views", "give at least one [[views]] with a scene")
    scenes = []
    for k, view in enumerate(views):
        for key in table(view, f"views[{k}]"):
            if key not in ("scene", "target", "camera"):
                fail(f"views[{k}].{key}", "unknown key; valid keys: scene, target, camera")
        for key in ("scene", "target"):
            if not isinstance(view.get(key, ""), str):
                fail(f"views[{k}].{key}", "must be a file name (relative to the problem file)")
        source = view.get("scene")
        if source is None:
            fail(f"views[{k}].scene", "is required: a scene file, or builtin:shaded_cylinder")
        for key in ("scene", "target"):
            if key in view and view[key] != "builtin:shaded_cylinder" and not (path.parent / view[key]).is_file():
                fail(f"views[{k}].{key}", f"{str(path.parent / view[key])!r} does not exist")
        scene = default_scene() if source == "builtin:shaded_cylinder" else load_scene(path.parent / source)
        if "camera" in view:
            scene = with_camera(scene, table(view["camera"], f"views[{k}].camera"), name)
        target = view.get("target")
        scenes.append((scene, path.parent / target if target else None))
    values = {}
    for p, value in truth.items():
        if p.endswith(".frame"):
            if value not in FRAMES:
                fail(f"truth.{p}", f"must be one of {', '.join(FRAMES)}; got {value!r}")
            values[p] = value
            continue
        try:
            shape = np.shape(resolve(scenes[0][0], p).get(scenes[0][0].lighting))
        except SceneError as error:
            fail(f"truth.{p}", error.message)
        items = value if isinstance(value, list) else [value]
        if not all(_number(x) for x in items) or np.shape(value) != shape:
            fail(f"truth.{p}", f"must be {'a number' if not shape else f'{shape[0]} numbers'}; got {value!r}")
        values[p] = np.asarray(value, dtype=np.float64)
    expect = table(data.get("expect", {}), "expect")
    for key in expect:
        if key != "entangled":
            fail(f"expect.{key}", "unknown key; valid keys: entangled")
    entangled = expect.get("entangled", [])
    if not isinstance(entangled, list) or not all(isinstance(p, str) and p in free for p in entangled):
        fail("expect.entangled", "must be an array of paths in free")
    options = table(data.get("fit", {}), "fit")
    for key, value in options.items():
        if key not in _FIT_OPTIONS:
            fail(f"fit.{key}", f"unknown key; valid keys: {', '.join(_FIT_OPTIONS)}")
        valid, what = _FIT_OPTIONS[key]
        if not valid(value):
            fail(f"fit.{key}", f"must be {what}; got {value!r}")
    if not isinstance(data.get("description", ""), str):
        fail("description", "must be a string")
    return FittingProblem(
        name=path.stem,
        description=str(data.get("description", "")),
        free=tuple(free),
        truth=values,
        entangled=tuple(entangled),
        views=tuple(scenes),
        options=dict(options),
    )
