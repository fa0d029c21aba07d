"""Values as JSON has them: numpy arrays and scalars as lists and numbers, NaN and infinity as
null, tuples as lists; what results' `to_dict()` return. A float32 value becomes the shortest
decimal that reads back as the same float32 (0.1, not 0.10000000149011612)."""

import dataclasses
import math

import numpy as np


def plain(value):
    """`value` with every numpy array and scalar made a Python list or number, NaN and infinite
    floats None, dicts, lists, tuples and dataclasses (as dicts) converted item by item."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return fields(value, None)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return plain(widened(value).tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def fields(record, names) -> dict:
    """The dataclass `record`'s fields `names` (all of them when None), made plain."""
    names = names or [f.name for f in dataclasses.fields(record)]
    return {name: plain(getattr(record, name)) for name in names}


def widened(value) -> np.ndarray:
    """`value` as a numpy array, float32 values as the float64 of their shortest decimal (that
    of `str`, which reads back as the same float32); other dtypes as they are."""
    value = np.asarray(value)
    if value.dtype != np.float32:
        return value
    return np.array([float(str(x)) for x in value.ravel()], np.float64).reshape(value.shape)
