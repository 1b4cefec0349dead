"""One parser for the numbers quadhzd reads from files and options.

Every number that comes from outside -- a command-line option, a cell of a library's
``index.csv``, a value of a gait file's ``meta_json`` or of a cycle JSON file -- goes through
:func:`parse_number` (a value) or :func:`json_loads` (a JSON text), so that the same rules hold
everywhere:

- the text of a number holds at most :data:`MAX_DIGITS` digits and :data:`MAX_CHARS`
  characters (a 401-digit integer does not reach ``float()``, where it overflows);
- a number is finite (no nan, inf, or ``1e400`` that overflows to inf);
- a number is in its range (``low``/``high``, open or closed) and, where asked, an integer;
- booleans are not numbers.

:class:`NumberError` says what was expected and what was given, shortened to a readable length;
the callers put the file, field or flag in front of it and raise their own error type (the
CLI exits 2 with that one line).

:data:`MAX_MAGNITUDE` bounds every number of a gait file's arrays (the shipped files stay
below 1e4: ``ddq`` peaks at 9.2e3), so that a finite but absurd value (an ``x_star`` of 1e300)
is refused on loading instead of overflowing in a later product.
"""

from __future__ import annotations

import json
import math
import numbers as _numbers
import re

import numpy as np

from ..errors import QuadhzdError

MAX_DIGITS = 30  # digits in the text of one number
MAX_CHARS = 100  # characters in the text of one number (spaces, sign, exponent included)
MAX_MAGNITUDE = 1e9  # of any number in a gait file's arrays


class NumberError(QuadhzdError):
    """A number that is not one, too long, not finite or out of range.  ``expected`` and
    ``got`` are the two halves of the message; ``syntax`` is true when the value is not a
    number at all (text, too many digits), false when it is one out of range."""

    def __init__(self, expected, got, syntax=False):
        super().__init__(f"expected {expected}, got {got}")
        self.expected, self.got, self.syntax = expected, got, syntax

    def __reduce__(self):
        return (type(self), (self.expected, self.got, self.syntax))


def _g(x):
    return f"{x:g}" if isinstance(x, float) else str(x)


def bounds(low=None, high=None, *, above=False, below=False) -> str:
    """">= 0 and <= 10", "> 0", ...: the range part of a message ('' without bounds)."""
    parts = ([] if low is None else [f"{'>' if above else '>='} {_g(low)}"]) + (
        [] if high is None else [f"{'<' if below else '<='} {_g(high)}"])
    return " and ".join(parts)


def expectation(low=None, high=None, *, above=False, below=False, integer=False) -> str:
    """"a finite number > 0 and <= 10", "an integer >= 1", ...: what a value must be."""
    what = "an integer" if integer else "a finite number"
    rng = bounds(low, high, above=above, below=below)
    return f"{what} {rng}" if rng else what


def shown(value) -> str:
    """``value`` for a message, at most about 40 characters (a 401-digit integer is named by
    its digit count, a long text cut)."""
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, _numbers.Integral):
        value = int(value)
        if abs(value) >= 10**MAX_DIGITS:
            return f"an integer of {len(str(abs(value)))} digits" if abs(value) < 10**4000 else \
                "an integer of over 4000 digits"
        return str(value)
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else f"{value[:24]!r}... ({len(value)} characters)"
    text = repr(value)
    return text if len(text) <= 40 else text[:36] + "..."


def _digits(text: str) -> int:
    return sum(c.isdigit() for c in text)


def _text_syntax(text, expected):
    if len(text) > MAX_CHARS or _digits(text) > MAX_DIGITS:
        raise NumberError(expected, f"{shown(text)}: over {MAX_DIGITS} digits" if _digits(text) > MAX_DIGITS
                          else f"{shown(text)}: over {MAX_CHARS} characters", syntax=True)


def parse_number(value, low=None, high=None, *, above=False, below=False, integer=False,
                 integral_floats=False):
    """The number ``value`` (a text, a Python or numpy number) as a float, or an int with
    ``integer``, checked: finite, >= ``low`` (> with ``above``), <= ``high`` (< with
    ``below``), at most :data:`MAX_DIGITS` digits.  A text is read as Python's ``int()`` /
    ``float()`` read it (surrounding spaces, ``1_000``); with ``integer`` a text must be an
    integer literal unless ``integral_floats`` (then "12.0" is 12 too).  Raises
    :class:`NumberError`."""
    expected = expectation(low, high, above=above, below=below, integer=integer)
    if isinstance(value, (bool, np.bool_)) or value is None:
        raise NumberError(expected, shown(value), syntax=True)
    if isinstance(value, (str, bytes)):
        text = value.decode("ascii", "replace") if isinstance(value, bytes) else value
        _text_syntax(text, expected)
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            v = None
            if integer and integral_floats:
                try:
                    f = float(text)
                except ValueError:
                    f = math.nan
                if math.isfinite(f) and f == int(f):
                    v = int(f)
        if v is None:
            raise NumberError(expected, shown(text), syntax=True)
        got = shown(text)
    elif isinstance(value, _numbers.Integral):
        v = int(value)
        if abs(v) >= 10**MAX_DIGITS:
            raise NumberError(expected, shown(v), syntax=True)
        got = shown(v)
    elif isinstance(value, _numbers.Real):
        v = float(value)
        got = shown(v)
        if integer:
            if not (math.isfinite(v) and v == int(v) and integral_floats):
                raise NumberError(expected, got, syntax=not math.isfinite(v))
            v = int(v)
    else:
        raise NumberError(expected, shown(value) if not isinstance(value, (list, dict, tuple))
                          else f"a {type(value).__name__}", syntax=True)
    if isinstance(v, float) and not math.isfinite(v):
        raise NumberError(expected, got)
    if (low is not None and (v <= low if above else v < low)) or (
            high is not None and (v >= high if below else v > high)):
        raise NumberError(expected, got)
    return v


# ---------------------------------------------------------------------------------- JSON
class _Literal(Exception):
    def __init__(self, text):
        self.text = text


def _int(text):
    if _digits(text) > MAX_DIGITS:
        raise _Literal(text)
    return int(text)


def _float(text):
    if _digits(text) > MAX_DIGITS or len(text) > MAX_CHARS:
        raise _Literal(text)
    v = float(text)
    return v if math.isfinite(v) else None  # 1e400: stored as null, like NaN


def json_loads(text: str):
    """``json.loads`` with the number rules: a literal of more than :data:`MAX_DIGITS` digits is
    refused (:class:`NumberError`, naming its position); ``NaN``, ``Infinity`` and a literal that
    overflows (``1e400``) become ``None``, as quadhzd writes non-finite numbers (strict JSON).
    Other errors are ``json.loads``'s (``json.JSONDecodeError``, ``RecursionError``)."""
    try:
        return json.loads(text, parse_int=_int, parse_float=_float, parse_constant=lambda _: None)
    except _Literal as exc:
        at = text.find(exc.text)
        keys = re.findall(r'"([^"\\]{1,60})"\s*:', text[max(0, at - 4000):at]) if at >= 0 else []
        where = (f" at char {at}" if at >= 0 else "") + (f" (key '{keys[-1]}')" if keys else "")
        raise NumberError(f"numbers of at most {MAX_DIGITS} digits",
                          f"a number of {_digits(exc.text)} digits{where}", syntax=True) from None


def finite_json(obj):
    """``obj`` with every non-finite float (nan, inf) replaced by None: strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    return obj


def strict_dumps(obj, **kwargs) -> str:
    """``json.dumps`` of ``obj`` as strict JSON: non-finite numbers written as null."""
    return json.dumps(finite_json(obj), allow_nan=False, **kwargs)


# -------------------------------------------------------------------------------- arrays
def first_out_of_range(arr, bound=MAX_MAGNITUDE):
    """(index tuple, value) of the first value of ``arr`` that is not finite or exceeds
    ``bound`` in magnitude, or None (a non-numeric array: None)."""
    arr = np.asarray(arr)
    if arr.dtype.kind not in "iufc" or arr.size == 0:
        return None
    if arr.dtype.kind in "iu":
        bad = np.abs(arr.astype(float)) > bound
    else:
        with np.errstate(invalid="ignore", over="ignore"):
            bad = ~np.isfinite(arr) | (np.abs(arr) > bound)
    if not bad.any():
        return None
    idx = tuple(int(i) for i in np.argwhere(bad)[0]) if arr.ndim else ()
    return idx, arr[idx]
