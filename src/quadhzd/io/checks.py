"""The checks a gait file's values go through, one-line errors naming the file and the field.

Shared by the gait (:mod:`.gaitfile`), its typed parts (:mod:`.parts`) and the stored
dictionary (:mod:`.stored`): an array's dtype, shape and range, a value as plain JSON.  Imports
nothing of quadhzd above :mod:`quadhzd.io.numbers`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from ..errors import GaitFileError
from .numbers import MAX_MAGNITUDE, NumberError, finite_json, first_out_of_range, json_loads


def fail(src: str, msg: str) -> NoReturn:
    raise GaitFileError(f"{src}: {msg}")


def real_array(src: str, name: str, value: ArrayLike, kinds: str = "biuf") -> np.ndarray:
    """``value`` as an array of one of the dtype ``kinds``, or a one-line error naming ``name``."""
    arr = np.asarray(value)
    if arr.dtype.kind not in kinds:
        what = "an integer" if kinds == "biu" else "a real number"
        fail(src, f"field '{name}' has dtype {arr.dtype}, expected {what} array")
    return arr


def check_finite(src: str, name: str, arr: np.ndarray) -> None:
    """Every value of ``arr`` finite and at most :data:`~quadhzd.io.numbers.MAX_MAGNITUDE` in
    magnitude; else the field and the index of its first bad value."""
    bad = first_out_of_range(arr)
    if bad is not None:
        idx, value = bad
        where = f" at index [{', '.join(map(str, idx))}]" if idx else ""
        if np.isfinite(value):
            fail(src, f"field '{name}' has the value {value:.3g}{where}, over the bound of "
                      f"{MAX_MAGNITUDE:g} in magnitude; every number must be finite and at most {MAX_MAGNITUDE:g}")
        fail(src, f"field '{name}' has a non-finite value ({value}){where}; every number must "
                  "be finite")


def check_shape(src: str, name: str, arr: np.ndarray, expected: tuple[int, ...], label: str) -> None:
    if arr.shape != expected:
        fail(src, f"field '{name}' has shape {arr.shape}, expected {label}")


def frozen(arr: np.ndarray) -> np.ndarray:
    """``arr`` (a copy when it is a view of writeable memory) made read-only: a part of a frozen
    gait does not change under its owner."""
    out = np.array(arr, copy=True)
    out.flags.writeable = False
    return out


def checked_array(src: str, name: str, value: ArrayLike, kinds: str = "biuf", dtype: Any = float,
                  ndim: int | None = None) -> np.ndarray:
    """A finite, read-only array of ``dtype`` from ``value`` (of the dtype ``kinds``, ``ndim``
    dimensions when given)."""
    arr = real_array(src, name, value, kinds)
    if ndim is not None and arr.ndim != ndim:
        fail(src, f"field '{name}' has shape {arr.shape}, expected {ndim} dimension{'s' * (ndim != 1)}")
    arr = arr.astype(dtype)
    check_finite(src, name, arr)
    return frozen(arr)


def json_default(obj: object) -> object:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def plain_json(src: str, name: str, value: object) -> Any:
    """``value`` as plain JSON data (dicts, lists, str, int, float, bool, None; numpy numbers
    and arrays as their Python values, non-finite floats as None), a deep copy: a value that
    is saved and loaded again compares equal to it."""
    try:
        return finite_json(json_loads(json.dumps(value, default=json_default)))
    except NumberError as exc:
        fail(src, f"field '{name}': {exc}")
    except (TypeError, ValueError) as exc:
        fail(src, f"field '{name}' cannot be written as JSON ({exc})")
    except RecursionError:
        fail(src, f"field '{name}' is nested too deeply")


def json_object(src: str, name: str, value: object) -> dict[str, Any]:
    """:func:`plain_json` of a JSON object (a mapping), or a one-line error."""
    if not isinstance(value, Mapping):
        fail(src, f"field '{name}' must be a JSON object, got {json_kind(value)}")
    out: dict[str, Any] = plain_json(src, name, dict(value))
    return out


def json_kind(obj: object) -> str:
    return {list: "list", tuple: "list", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null", dict: "object"}.get(type(obj), type(obj).__name__)
