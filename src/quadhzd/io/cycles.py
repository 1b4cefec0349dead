"""A gait cycle read from a file: a cycle JSON file (:func:`load_cycle`) and a cycle as the
command line names it (:func:`cycle_from`: a preset, a JSON file or a gait file).

The cycle itself is data of the hybrid layer (:class:`quadhzd.hybrid.GaitCycle` and its
``to_dict``/``from_dict``); reading the file is this layer's, so that ``hybrid/`` imports
nothing from ``io/`` (the gait file holds a cycle: ``io`` sits above ``hybrid``).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import CycleError
from ..hybrid import GAITS, GaitCycle, builtin_cycle, standing
from .gaitfile import Gait
from .numbers import NumberError, json_loads


def load_cycle(path) -> GaitCycle:
    """The cycle of a JSON file (one :meth:`GaitCycle.to_dict` object); one-line
    :class:`~quadhzd.errors.CycleError` naming the file on any problem."""
    path = Path(path)
    if not path.exists():
        raise CycleError(f"{path}: no such file")
    if not path.is_file():
        raise CycleError(f"{path}: is a directory or special file (FIFO, device), not a cycle JSON file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CycleError(f"{path}: cannot be read ({type(exc).__name__})") from None
    try:
        data = json_loads(text)
    except NumberError as exc:
        raise CycleError(f"{path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise CycleError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column "
                         f"{exc.colno})") from None
    except RecursionError:
        raise CycleError(f"{path}: JSON nested too deeply") from None
    try:
        return GaitCycle.from_dict(data)
    except CycleError as exc:
        raise CycleError(f"{path}: {exc}") from None


def cycle_from(spec) -> GaitCycle:
    """A cycle by built-in name (:data:`~quadhzd.hybrid.GAITS` or ``stand``), from a JSON file
    (:func:`load_cycle`), or stored in a gait file (``.npz``, :attr:`quadhzd.io.gaitfile.Gait.cycle`);
    one-line :class:`~quadhzd.errors.QuadhzdError` otherwise."""
    spec = str(spec)
    if spec in GAITS:
        return builtin_cycle(spec)
    if spec == "stand":
        return standing()
    if spec.endswith(".npz"):
        return Gait.load(spec).cycle
    if spec.endswith(".json") or Path(spec).is_file():
        return load_cycle(spec)
    raise CycleError(f"cycle '{spec}': not a built-in cycle ({', '.join(GAITS)}, stand), a .json "
                     "cycle file or a .npz gait file")
