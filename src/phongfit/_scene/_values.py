"""The checks of one value of a scene file: its type, its range, its shape, each failing with
one line that names the file and the key."""

import difflib
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._errors import SceneError
from .._limits import over

# the largest magnitude a number may have: its square, and the product of two, stay finite in
# float32 (3.4e38), so that distances, dot products and colour products never overflow
MAX_MAGNITUDE = 1e18


class ValueReader:
    """Reads values of one scene's data, naming `source` and the key in every error."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str):
        raise SceneError(self.source, key, message)

    def table(self, value: Any, key: str, allowed: Sequence[str] | None) -> dict:
        if not isinstance(value, Mapping):
            self.fail(key or "<top level>", f"must be a table; got {_type(value)}")
        if allowed is not None:
            for name in value:
                if name not in allowed:
                    close = difflib.get_close_matches(str(name), allowed, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(allowed)}"
                    self.fail(f"{key}.{name}" if key else str(name), f"unknown key{hint}")
        return dict(value)

    def array(self, data: dict, key: str) -> list:
        return self.list(data.get(key, []), key)

    def list(self, value: Any, key: str) -> list:
        if not isinstance(value, (list, tuple)):
            self.fail(key, f"must be an array; got {_type(value)}")
        return list(value)

    def number(self, value: Any, key: str, low=None, high=None, open_low=False, open_high=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number; got {_type(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(key, f"must be finite; got {x}")
        if abs(x) > MAX_MAGNITUDE:
            self.fail(
                key, f"must be at most {MAX_MAGNITUDE:g} in magnitude (float32 squares overflow beyond); got {x:g}"
            )
        below = low is not None and (x <= low if open_low else x < low)
        above = high is not None and (x >= high if open_high else x > high)
        if below or above:
            lo = "(" if open_low else "["
            hi = ")" if open_high else "]"
            span = f"{lo}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{hi}"
            self.fail(key, f"must be in {span}; got {x:g}")
        return x

    def integer(self, value: Any, key: str, low: int, high: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                self.fail(key, f"must be a whole number in [{low}, {high}]; got {value!r}")
        if not low <= value <= high:
            self.fail(key, f"must be in [{low}, {high}]; got {value}")
        return value

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false; got {value!r}")
        return value

    def choice(self, value: Any, key: str, options: Sequence[str]) -> str:
        if value not in options or not isinstance(value, str):
            close = difflib.get_close_matches(str(value), options, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.fail(key, f"must be one of {', '.join(repr(o) for o in options)}; got {value!r}{hint}")
        return value

    def floats(self, value: Any, key: str, n: int, positive: bool = False) -> np.ndarray:
        items = self.list(value, key)
        if len(items) != n:
            self.fail(key, f"must have {n} numbers; got {len(items)}")
        low = 0.0 if positive else None
        return np.array([self.number(x, f"{key}[{j}]", low=low, open_low=positive) for j, x in enumerate(items)])

    def colour(self, value: Any, key: str) -> np.ndarray:
        """RGBA; an RGB triple gets alpha 1. GL never clamps colours on input."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        items = self.list(value, key)
        if len(items) not in (3, 4):
            self.fail(key, f"must be RGBA (4 numbers) or RGB (3); got {len(items)} numbers")
        rgba = [self.number(x, f"{key}[{j}]") for j, x in enumerate(items)]
        return np.array(rgba + [1.0] * (4 - len(rgba)))

    def colors(self, value: Any, key: str, count: int) -> np.ndarray:
        """Per-vertex colours: `count` rows, each RGB or RGBA (all the same) in [0, 1]."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        items = self.list(value, key)
        if len(items) != count:
            self.fail(key, f"has {len(items)} rows; one per vertex ({count}) is needed")
        width = len(self.list(items[0], f"{key}[0]")) if items else 3
        if width not in (3, 4):
            self.fail(f"{key}[0]", f"must be RGB (3 numbers) or RGBA (4); got {width} numbers")
        rows = []
        for i, row in enumerate(items):
            row = self.list(row, f"{key}[{i}]")
            if len(row) != width:
                self.fail(f"{key}[{i}]", f"must have {width} numbers, as {key}[0] has; got {len(row)}")
            rows.append([self.number(x, f"{key}[{i}][{j}]", 0.0, 1.0) for j, x in enumerate(row)])
        return np.array(rows, dtype=np.float64).reshape(-1, width)

    def matrix(self, value: Any, key: str) -> np.ndarray:
        rows = self.list(value, key)
        if len(rows) != 4:
            self.fail(key, f"must be 4 rows of 4 numbers (row-major); got {len(rows)} rows")
        m = np.array([self.floats(r, f"{key}[{i}]", 4) for i, r in enumerate(rows)])
        if abs(np.linalg.det(m[:3, :3])) < 1e-12 * max(1.0, np.abs(m[:3, :3]).max() ** 3):
            self.fail(key, "its upper 3x3 is singular; normals need its inverse")
        return m

    def rows(self, value: Any, key: str, kind: type, variable: str) -> np.ndarray:
        items = self.list(value, key)
        if message := over(len(items), "rows", variable):
            self.fail(key, f"has {message}")
        if kind is float:
            out = [self.floats(r, f"{key}[{i}]", 3) for i, r in enumerate(items)]
            return np.array(out, dtype=np.float64).reshape(-1, 3)
        out = [
            [self.integer(x, f"{key}[{i}][{j}]", 0, 2**62) for j, x in enumerate(self.list(r, f"{key}[{i}]"))]
            for i, r in enumerate(items)
        ]
        for i, r in enumerate(out):
            if len(r) != 3:
                self.fail(f"{key}[{i}]", f"a face has 3 vertex indices; got {len(r)}")
        return np.array(out, dtype=np.int64).reshape(-1, 3)


def _type(value: Any) -> str:
    return {bool: "a boolean", str: "a string", int: "a number", float: "a number", type(None): "nothing"}.get(
        type(value),
        "a table"
        if isinstance(value, Mapping)
        else "an array"
        if isinstance(value, (list, tuple))
        else type(value).__name__,
    )
