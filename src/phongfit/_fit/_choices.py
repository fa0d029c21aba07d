"""A light's frame: a choice between two fits, not a value a gradient follows."""

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from .._errors import ArgumentError
from .._params import parse
from .._scene import FRAMES, Scene
from ._result import FitResult, Fitted

__all__ = ["FRAMES", "fit_choice", "is_choice", "with_choices"]


def is_choice(scene: Scene, path: str) -> bool:
    """Whether `path` names a light's frame (`lights.N.frame`) in `scene`."""
    return parse(scene, path).is_frame


def with_choices(scene: Scene, choices: Mapping[str, str], reference=None) -> Scene:
    """The scene with each `lights.N.frame` of `choices` set (`Scene.with_light_frame`), seen
    from the `reference` camera (default: the scene's)."""
    for path, frame in choices.items():
        if frame not in FRAMES:
            raise ArgumentError("free", path, f"a light's frame is one of {', '.join(FRAMES)}; got {frame!r}")
        scene = scene.with_light_frame(parse(scene, path).index, frame, reference)
    return scene


def fit_choice(fit, path: str, scenes: list[Scene], targets, free: Sequence[str], **arguments) -> FitResult:
    """A discrete choice (a light's frame) fitted by `fit`ting every alternative and keeping the
    one that explains the images best."""
    rest = [p for p in free if p != path]
    if not rest:
        raise ArgumentError(
            "free", path, "free the light's position with it: its frame changes what the position means"
        )
    results = {}
    for frame in FRAMES:
        hypothesis = [with_choices(s, {path: frame}, reference=scenes[0].camera) for s in scenes]
        results[frame] = fit(hypothesis, targets, rest, **arguments)
    best = min(results, key=lambda f: results[f].cost)
    r = results[best]
    start = scenes[0].light(parse(scenes[0], path).index).frame
    return dataclasses.replace(
        r,
        fitted=Fitted(
            values={path: best, **r.values},
            stderr={path: np.nan, **r.stderr},
            start={path: start, **r.start},
            hypotheses={path: {f: results[f].cost for f in FRAMES}},
        ),
    )
