"""One serializer for every result: ``to_jsonable(obj)`` -> plain JSON data (dict, list, str, number, None).

The rules, applied recursively:

    has ``as_dict()``  -> to_jsonable(obj.as_dict())   (the result chooses what is written)
    dataclass          -> {field: value}
    dict               -> {str(key): value}
    list, tuple        -> list
    numpy / JAX array  -> nested lists (``tolist()``)
    float, np.floating -> float; non-finite (inf, nan) -> None, so the output is strict JSON
    int, np.integer    -> int;  bool, np.bool_ -> bool
    enum.Enum          -> its ``.name`` (``Status.CONVERGED`` -> "CONVERGED")
    pathlib.PurePath   -> str
    str, None          -> unchanged

Anything else raises ``TypeError`` naming the type: a result that cannot be written is a bug to
see, not a value to drop.

Results live in lower layers (horizon, certify, experiments) than this module, so they never
import it: a result is written by ``to_jsonable(result)`` at the edge (the commands). A result
that keeps data it does not write (trajectories, per-trial samples, a Solution) defines
``as_dict()`` returning the plain selection, enums and arrays included; this module converts them.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import PurePath
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON data (the rules are in the module docstring)."""
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, enum.Enum):
        return obj.name
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if callable(getattr(obj, "as_dict", None)) and not isinstance(obj, type):
        return to_jsonable(obj.as_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__"):
        return to_jsonable(np.asarray(obj).tolist())
    raise TypeError(f"to_jsonable: cannot serialize a {type(obj).__name__}; give it a dataclass or as_dict() form")
