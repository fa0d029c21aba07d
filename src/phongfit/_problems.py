"""Fitting problems as data: views (scene files, optionally real targets), the free paths, the
hidden true values that synthesise targets, and the outcome the fit must reach."""

import dataclasses
import math
import pathlib
import tomllib
from typing import Any

import numpy as np

from ._errors import ArgumentError, SceneError
from ._fit import FRAMES, LOSSES, SOLVERS, FitResult, fit, with_choices
from ._params import parametrize, parse, resolve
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

    @property
    def synthesised(self) -> bool:
        """Whether every view's target is rendered from `truth` (no view names a target file):
        only such a problem has a noise-free target its own model matches exactly."""
        return all(target is None for _, target in self.views)

    def targets(self, eight_bit: bool = False, noise: float = 0.0, seed: int = 0) -> list[np.ndarray]:
        """Each view's target: its file (as it is: no noise, no rounding), or its render at the
        true values, with Gaussian noise of standard deviation `noise` and 8-bit rounding if asked."""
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
        """What the result gets wrong against the expected outcome (empty: all met): each value
        within `rtol` of the truth, or, where a view's target is a file (another renderer's), within
        3 of the fit's standard errors."""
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
                    failures.append(
                        f"{path}: the true {self.truth[path]} is outside the interval ({low:.4g}, {high:.4g}] found"
                    )
                continue
            truth, value = np.asarray(self.truth[path]), result.values[path]
            if not self.synthesised:  # a target another renderer made: judged by the errors the fit reports
                z = float(np.max(np.abs(value - truth) / result.stderr[path]))
                if not z <= 3:
                    failures.append(f"{path}: fitted {value} vs true {truth}: {z:.3g} standard errors away (> 3)")
                continue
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
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as error:
        raise SceneError(str(path), "", f"cannot read the fitting problem ({error})") from None
    reader = _ProblemReader(path)
    for key in data:
        if key not in _KEYS:
            reader.fail(key, f"unknown key; valid keys: {', '.join(_KEYS)}")
    free = data.get("free")
    if not isinstance(free, list) or not free or not all(isinstance(p, str) for p in free):
        reader.fail("free", "must be a non-empty array of parameter paths")
    if not isinstance(data.get("description", ""), str):
        reader.fail("description", "must be a string")
    views = reader.views(data.get("views", []))
    return FittingProblem(
        name=path.stem,
        description=str(data.get("description", "")),
        free=tuple(free),
        truth=reader.truth(reader.table(data.get("truth", {}), "truth"), free, views[0][0]),
        entangled=reader.entangled(reader.table(data.get("expect", {}), "expect"), free),
        views=views,
        options=reader.options(reader.table(data.get("fit", {}), "fit")),
    )


class _ProblemReader:
    """Reads one fitting problem's tables, naming the file and the key in every error."""

    def __init__(self, path: pathlib.Path):
        self.path = path
        self.name = str(path)

    def fail(self, key: str, message: str):
        raise SceneError(self.name, key, message)

    def table(self, value, key: str) -> dict:
        if not isinstance(value, dict):
            self.fail(key, "must be a table")
        return value

    def views(self, views) -> tuple[tuple[Scene, pathlib.Path | None], ...]:
        if not isinstance(views, list) or not views:
            self.fail("views", "give at least one [[views]] with a scene")
        return tuple(self.view(self.table(view, f"views[{k}]"), f"views[{k}]") for k, view in enumerate(views))

    def view(self, view: dict, at: str) -> tuple[Scene, pathlib.Path | None]:
        for key in view:
            if key not in ("scene", "target", "camera"):
                self.fail(f"{at}.{key}", "unknown key; valid keys: scene, target, camera")
        for key in ("scene", "target"):
            if not isinstance(view.get(key, ""), str):
                self.fail(f"{at}.{key}", "must be a file name (relative to the problem file)")
        source = view.get("scene")
        if source is None:
            self.fail(f"{at}.scene", "is required: a scene file, or builtin:shaded_cylinder")
        base = self.path.parent
        for key in ("scene", "target"):
            if key in view and view[key] != "builtin:shaded_cylinder" and not (base / view[key]).is_file():
                self.fail(f"{at}.{key}", f"{str(base / view[key])!r} does not exist")
        scene = default_scene() if source == "builtin:shaded_cylinder" else load_scene(base / source)
        if "camera" in view:
            scene = with_camera(scene, self.table(view["camera"], f"{at}.camera"), self.name)
        target = view.get("target")
        return scene, base / target if target else None

    def truth(self, truth: dict, free: list[str], scene: Scene) -> dict:
        missing = [p for p in free if p not in truth]
        if missing:
            self.fail("truth", f"gives no true value for {', '.join(missing)}")
        return {p: self.true_value(p, value, scene) for p, value in truth.items()}

    def true_value(self, p: str, value, scene: Scene):
        try:
            is_frame = parse(scene, p).is_frame
            if is_frame:
                if value not in FRAMES:
                    self.fail(f"truth.{p}", f"must be one of {', '.join(FRAMES)}; got {value!r}")
                return value
            shape = np.shape(resolve(scene, p).get(scene.lighting))
        except ArgumentError as error:  # the path's, from parse or resolve
            self.fail(f"truth.{p}", error.message)
        items = value if isinstance(value, list) else [value]
        if not all(_number(x) for x in items) or np.shape(value) != shape:
            self.fail(f"truth.{p}", f"must be {'a number' if not shape else f'{shape[0]} numbers'}; got {value!r}")
        return np.asarray(value, dtype=np.float64)

    def entangled(self, expect: dict, free: list[str]) -> tuple[str, ...]:
        for key in expect:
            if key != "entangled":
                self.fail(f"expect.{key}", "unknown key; valid keys: entangled")
        entangled = expect.get("entangled", [])
        if not isinstance(entangled, list) or not all(isinstance(p, str) and p in free for p in entangled):
            self.fail("expect.entangled", "must be an array of paths in free")
        return tuple(entangled)

    def options(self, options: dict) -> dict:
        for key, value in options.items():
            if key not in _FIT_OPTIONS:
                self.fail(f"fit.{key}", f"unknown key; valid keys: {', '.join(_FIT_OPTIONS)}")
            valid, what = _FIT_OPTIONS[key]
            if not valid(value):
                self.fail(f"fit.{key}", f"must be {what}; got {value!r}")
        return dict(options)
