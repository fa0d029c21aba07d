"""Size caps on what a small input can make phongfit allocate: pixels (a camera's width × height,
a target image's) and mesh vertices and faces. Each is generous for real work (a 4096² image, a
10-million-vertex mesh) and can be raised, or lowered, by an environment variable."""

import os

from ._errors import SceneError

# environment variable: default
DEFAULTS = {
    "PHONGFIT_MAX_PIXELS": 4096 * 4096,
    "PHONGFIT_MAX_VERTICES": 10_000_000,
    "PHONGFIT_MAX_FACES": 20_000_000,
}


def limit(variable: str) -> int:
    """The cap named by `variable`: its environment value if set, else its default."""
    text = os.environ.get(variable)
    if text is None:
        return DEFAULTS[variable]
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise SceneError(variable, "", f"must be a whole number of at least 1; got {text!r}")
    return value


def over(count: int, what: str, variable: str) -> str | None:
    """None if `count` `what` are within the cap, else the message saying so."""
    cap = limit(variable)
    if count <= cap:
        return None
    return f"{count} {what}, over the limit of {cap} (set {variable} to raise it)"
