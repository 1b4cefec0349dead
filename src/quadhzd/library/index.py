"""The library's index table: one CSV file, ``index.csv``, with a row per entry.

Why CSV and not Parquet: the table is small (a row per gait, hundreds at most), it is rewritten
whole and atomically after every entry (so a crash never leaves half a row), and CSV needs no
new dependency (Parquet would bring pyarrow, ~100 MB) while every tool reads it (pandas,
spreadsheets, ``csv`` in the standard library, ``awk``).  The gait files themselves stay in
today's ``.npz`` format, one file per entry, next to the table.

Columns (:data:`COLUMNS`; an empty cell is "not applicable", e.g. ``rho`` when not stabilized,
the costs of a failed entry):

=====================  ======================================================================
``robot``              robot name (``Robot.name``)
``urdf_sha256``        sha256 of the URDF the entry was solved on
``gait``               gait (cycle) name
``speed``              target mean forward speed [m/s]
``status``             ``ok`` (solved, gait file written) or ``failed`` (see ``reason``)
``cost``               the NLP cost, integral of ``|u|^2`` over the half cycle [N^2 m^2 s]
``cost_of_transport``  mechanical cost of transport: integral of ``sum_j |u_j dq_j|`` over the
                       half cycle divided by ``m g`` times the distance travelled (no unit)
``max_abs_u``          largest joint torque magnitude [N m]
``min_normal_force``   smallest stance-foot normal force [N]
``rho``                spectral radius of the Poincare map after stabilization (``--stabilize``)
``solve_time``         wall time of the solve that produced the entry [s]
``file``               gait file name, relative to the library folder and inside it (see below)
``options_digest``     :meth:`ProblemOptions.digest` of the options without the speed: the
                       entries of one build share it
``nodes``              collocation intervals per domain
``mean_speed``         achieved mean forward speed [m/s]
``iterations``         Ipopt iterations of that solve
``warm_from``          ``seed`` (the built-in seed) or the speed of the entry it was warm
                       started from
``attempts``           solves tried for this entry (a failed warm start is retried)
``total_time``         wall time of all of its attempts [s]
``reason``             for a failed entry: every attempt's outcome (``from 0.35: <Ipopt
                       status>; seed: <Ipopt status>``)
``stability``          with ``--stabilize``: the stabilization status
                       (``already_stable``, ``stabilized``, ``failed``, ``not_converged``, ``error: ...``)
``stable_file``        the stabilized gait file, when stabilization succeeded
``worker``             ``host:pid`` of the process that solved it
``created``            ISO 8601 UTC time the entry was recorded
=====================  ======================================================================

An entry is identified by ``(robot, urdf_sha256, gait, speed, options_digest)``
(:func:`entry_key`); a build skips every entry already in the table under that key.

A library folder is closed: ``file`` and ``stable_file`` name files inside it (a relative path
without ``..`` that, symlinks resolved, stays in the folder), and an ``ok`` row has a ``file``.
:meth:`Index.load` refuses any other row with a :class:`~quadhzd.errors.LibraryIndexError`, so
no command reads (or writes) a file outside the folder through its index.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..errors import LibraryIndexError, QuadhzdError
from ..io.files import atomic_write
from ..io.numbers import parse_number
from ..opt.options import MAX

INDEX_NAME = "index.csv"
COLUMNS = ("robot", "urdf_sha256", "gait", "speed", "status", "cost", "cost_of_transport",
           "max_abs_u", "min_normal_force", "rho", "solve_time", "file", "options_digest", "nodes",
           "mean_speed", "iterations", "warm_from", "attempts", "total_time", "reason", "stability",
           "stable_file", "worker", "created")
FLOATS = {"speed", "cost", "cost_of_transport", "max_abs_u", "min_normal_force", "rho",
          "solve_time", "mean_speed", "total_time"}
INTS = {"iterations", "attempts"}
SPEED_DECIMALS = 6  # speeds are compared (and keyed) at a micrometre per second
G = 9.81


def speed_key(speed) -> float:
    return round(float(speed), SPEED_DECIMALS)


def entry_key(row) -> tuple:
    """(robot, urdf_sha256, gait, speed, options_digest): what makes two entries the same."""
    return (str(row["robot"]), str(row["urdf_sha256"]), str(row["gait"]), speed_key(row["speed"]),
            str(row["options_digest"]))


def speed_label(speed) -> str:
    return format(speed_key(speed), ".6g")


def gait_file_name(robot, gait, speed, digest) -> str:
    return f"{robot}_{gait}_{speed_label(speed)}_{digest[:8]}.npz"


def cost_of_transport(gait, mass) -> float:
    """Mechanical cost of transport of a gait's half cycle: the integral of the absolute joint
    power ``sum_j |u_j dq_j|`` over ``m g`` times the distance travelled (NaN if it does not
    move forward)."""
    cols = gait.actuated_q_columns()
    power = np.abs(gait.u * gait.dq[:, cols]).sum(axis=1)
    t = gait.t
    work = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))
    distance = float(gait.q[-1, 0] - gait.q[0, 0])
    return work / (mass * G * distance) if distance > 1e-9 else float("nan")


def integral_u2(gait) -> float:
    """The integral of ``|u|^2`` over the half cycle (trapezoidal rule on the stored rows)."""
    p = np.sum(gait.u ** 2, axis=1)
    return float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(gait.t)))


def gait_numbers(gait, mass) -> dict:
    """The index columns that come from a solved gait itself."""
    sol = gait.solve
    s = sol.summary or {}
    max_u = s.get("max_abs_u")
    return {
        "cost": sol.cost,
        "cost_of_transport": cost_of_transport(gait, mass),
        "max_abs_u": (max(max_u.values()) if isinstance(max_u, dict) and max_u
                      else float(np.abs(gait.u).max())),
        "min_normal_force": s.get("min_normal_force"),
        "mean_speed": gait.mean_speed,
        "iterations": sol.iterations,
        "solve_time": sol.wall_time,
    }


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return str(value)


NONNEGATIVE = {"speed", "cost", "cost_of_transport", "max_abs_u", "rho", "solve_time", "total_time"}
REQUIRED_CELLS = ("robot", "urdf_sha256", "gait", "status", "options_digest")  # never empty


def _parse(name, text):
    """The value of the cell ``text`` of column ``name`` (None if empty); a number is checked by
    :func:`quadhzd.io.numbers.parse_number` (finite, in range, bounded digits): a
    :class:`~quadhzd.io.numbers.NumberError` names what was expected."""
    if text == "":
        return None
    if name in FLOATS:
        high = None
        if name == "speed":
            high = MAX["speed"]
        return parse_number(text, 0.0 if name in NONNEGATIVE else None, high)
    if name in INTS:
        return parse_number(text, 0, integer=True, integral_floats=True)
    return text


FILE_COLUMNS = ("file", "stable_file")


def _outside(directory, value):
    """Why the index cell ``value`` does not name a file inside ``directory``, or None."""
    if value is None or not str(value).strip():
        return "is empty"
    if "\0" in value:
        return "holds a NUL"
    path = Path(value)
    if path.is_absolute():
        return "is an absolute path"
    if ".." in path.parts:
        return "goes up with '..'"
    root = Path(directory).resolve()
    try:
        resolved = (root / path).resolve()
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop (OSError from Python 3.13)
        return "cannot be resolved (a symlink loop?)"
    if root not in resolved.parents:
        return f"resolves to {str(resolved)!r}, outside the folder (a symlink?)"
    return None


class Index:
    """The rows of ``DIR/index.csv`` by :func:`entry_key` (the last row of a key wins)."""

    def __init__(self, directory):
        self.directory = Path(directory)
        self.path = self.directory / INDEX_NAME
        self.rows: dict = {}

    @classmethod
    def load(cls, directory, missing_ok=True) -> Index:
        idx = cls(directory)
        if not idx.path.is_file():
            if missing_ok:
                return idx
            raise QuadhzdError(f"{idx.path}: no library index here (build one with `quadhzd library build`)")
        try:
            with open(idx.path, newline="") as fh:
                reader = csv.DictReader(fh)
                missing = [c for c in ("robot", "urdf_sha256", "gait", "speed", "status",
                                       "options_digest") if c not in (reader.fieldnames or ())]
                if missing:
                    raise QuadhzdError(f"{idx.path}: not a library index (no column {missing[0]!r})")
                for n, raw in enumerate(reader, start=2):
                    row = {}
                    for c in COLUMNS:
                        try:
                            row[c] = _parse(c, raw.get(c) or "")
                        except ValueError as exc:  # NumberError
                            raise LibraryIndexError(f"{idx.path}: line {n}: column '{c}': {exc}") from None
                    if row["speed"] is None:
                        raise LibraryIndexError(f"{idx.path}: line {n}: no speed")
                    for c in REQUIRED_CELLS:
                        if row[c] is None or not row[c].strip():
                            raise LibraryIndexError(f"{idx.path}: line {n}: column '{c}' is empty (expected "
                                                    f"the entry's {c.replace('_', ' ')})")
                    idx.check_files(row, f"line {n}")
                    idx.rows[entry_key(row)] = row
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise QuadhzdError(f"{idx.path}: cannot be read ({exc})") from None
        return idx

    def check_files(self, row, where=None):
        """Raise :class:`LibraryIndexError` unless the ``file`` and ``stable_file`` of ``row``
        are files inside the folder (and an ``ok`` row has a ``file``); ``where`` names the row
        (default: its gait and speed)."""
        where = where or "row"
        for column in FILE_COLUMNS:
            value = row.get(column)
            if value is None and (column != "file" or row.get("status") != "ok"):
                continue
            why = _outside(self.directory, value)
            if why:
                raise LibraryIndexError(
                    f"{self.path}: {where} ({row.get('gait')} at {speed_label(row['speed'])} m/s): "
                    f"{column} {value or ''!r} {why}; expected a file inside {self.directory}")

    def file(self, row, column="file"):
        """The path of ``row``'s ``column`` (checked: inside the folder), or None if empty."""
        self.check_files(row)
        return None if row.get(column) is None else self.directory / row[column]

    def files(self) -> list:
        """The index and every file its rows name: what a command on the library reads."""
        return [self.path] + [self.directory / r[c] for r in self.rows.values()
                              for c in FILE_COLUMNS if r.get(c)]

    def put(self, row):
        self.rows[entry_key(row)] = {c: row.get(c) for c in COLUMNS}

    def get(self, key):
        return self.rows.get(key)

    def sorted_rows(self) -> list:
        return sorted(self.rows.values(), key=lambda r: (r["robot"], r["gait"], r["options_digest"],
                                                         r["speed"]))

    def text(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(COLUMNS)
        for row in self.sorted_rows():
            w.writerow([_cell(row.get(c)) for c in COLUMNS])
        return buf.getvalue()

    def save(self):
        """Rewrite the whole table atomically (temporary file, then rename)."""
        text = self.text()
        atomic_write(self.path, lambda fh: fh.write(text), mode="w")
        return self.path
