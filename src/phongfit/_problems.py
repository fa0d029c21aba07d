"""Fitting problems as data: views (scene files, optionally real targets), the free paths, the
hidden true values that synthesise targets, and the outcome the fit must reach."""

import dataclasses
import pathlib
import tomllib
from typing import Any

import numpy as np

from ._errors import SceneError
from ._fit import FitResult, fit, with_choices
from ._params import parametrize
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
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
        return False


def load_problem(path: str | pathlib.Path) -> FittingProblem:
    path = pathlib.Path(path)
    name = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise SceneError(name, "", f"cannot read the fitting problem ({error})") from None
    for key in data:
        if key not in _KEYS:
            raise SceneError(name, key, f"unknown key; valid keys: {', '.join(_KEYS)}")
    free = data.get("free")
    if not isinstance(free, list) or not free or not all(isinstance(p, str) for p in free):
        raise SceneError(name, "free", "must be a non-empty array of parameter paths")
    truth = data.get("truth", {})
    missing = [p for p in free if p not in truth]
    if missing:
        raise SceneError(name, "truth", f"gives no true value for {', '.join(missing)}")
    views = []
    for k, view in enumerate(data.get("views", [])):
        for key in view:
            if key not in ("scene", "target", "camera"):
                raise SceneError(name, f"views[{k}].{key}", "unknown key; valid keys: scene, target, camera")
        source = view.get("scene")
        scene = default_scene() if source == "builtin:shaded_cylinder" else load_scene(path.parent / str(source))
        if "camera" in view:
            scene = with_camera(scene, view["camera"], name)
        target = view.get("target")
        views.append((scene, path.parent / target if target else None))
    if not views:
        raise SceneError(name, "views", "give at least one [[views]] with a scene")
    entangled = tuple(data.get("expect", {}).get("entangled", []))
    return FittingProblem(
        name=path.stem,
        description=str(data.get("description", "")),
        free=tuple(free),
        truth={p: v if isinstance(v, str) else np.asarray(v, dtype=np.float64) for p, v in truth.items()},
        entangled=entangled,
        views=tuple(views),
        options=dict(data.get("fit", {})),
    )
