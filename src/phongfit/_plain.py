"""Values as JSON has them: numpy arrays and scalars as lists and numbers, NaN and infinity as
null, tuples as lists; what results' `to_dict()` return."""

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
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def fields(record, names) -> dict:
    """The dataclass `record`'s fields `names` (all of them when None), made plain."""
    names = names or [f.name for f in dataclasses.fields(record)]
    return {name: plain(getattr(record, name)) for name in names}
