"""The gait result file: a versioned ``.npz`` that any tool can read with numpy alone.

A :class:`Gait` holds one designed periodic gait (one *half* cycle; the second half is the
left/right mirror of the first) and owns :meth:`Gait.save` / :meth:`Gait.load`.

Reading a gait file without quadhzd::

    import json, numpy as np
    with np.load("trot.npz", allow_pickle=False) as f:
        t, q, u = f["t"], f["q"], f["u"]
        meta = json.loads(str(f["meta_json"]))

Format, version 2
-----------------
Version 2 adds two ``meta_json`` keys to version 1, ``cycle`` and ``foot_frames`` (below); the
arrays are unchanged.  Version-1 files still load: their cycle is the built-in cycle of their ``gait`` name
(:func:`quadhzd.hybrid.builtin_cycle`), their foot frames those of the built-in robot of their
``robot`` name, both filled into :attr:`Gait.meta` on loading; saving such a gait writes version 2.

An uncompressed ``.npz`` archive (``numpy.savez``) with no object arrays, so
``np.load(path, allow_pickle=False)`` reads it.  ``K`` is the number of rows (time samples),
``V`` the number of domains of the half cycle, ``M`` the Bezier degree, ``F`` the number of
feet (4).  Each domain's block of rows includes both of its endpoints, so the rows at a domain
boundary appear twice; at an impact the two rows differ in ``dq`` (pre- and post-impact
velocity), at a lift-off they are equal.

=================  ===============  ==========================================================
field              dtype, shape     meaning
=================  ===============  ==========================================================
``format_version`` int, ()          ``2`` (``1`` is read too)
``robot``          str, ()          robot name, e.g. ``"vision60"``
``urdf_sha256``    str, ()          sha256 (hex) of the URDF the gait was designed on
``gait``           str, ()          gait name, e.g. ``"trot"``
``t``              float, (K,)      time [s], strictly increasing within a domain
``q``              float, (K, 18)   x, y, z [m], yaw, pitch, roll [rad], 12 joints [rad]
``dq``             float, (K, 18)   time derivative of ``q``
``ddq``            float, (K, 18)   second time derivative of ``q``
``u``              float, (K, 12)   joint torques [N m] in ``meta["actuated"]`` order
``domain``         int, (K,)        index into ``meta["domains"]`` of the row's domain
``lam``            float, (K, 3F)   contact forces [N], foot-major in ``meta["feet"]`` order,
                                    (fx, fy, fz) in the world frame; zeros for swing feet
``alpha``          float, (V, 12,   Bezier coefficients of the desired actuated-joint outputs
                   M+1)             of each domain: ``B(tau)`` with ``tau = (t - t0_v)/T_v``
                                    (see :mod:`quadhzd.model.bezier`)
``epsilon``        float, ()        output-dynamics gain of ``y'' = -2 eps y' - eps^2 y``
``meta_json``      str, ()          JSON object, keys below
=================  ===============  ==========================================================

``meta_json`` keys (all required; extra keys are allowed and kept):

- ``q_names``: 18 names of the columns of ``q``; ``actuated``: 12 joint names (the columns
  of ``u`` and the rows of ``alpha[v]``).  Actuated joint ``j`` is the column of ``q`` named
  ``actuated[j]`` (if the names do not match, column ``6 + j``).
- ``feet``: foot names, e.g. ``["FL", "FR", "RL", "RR"]``.
- ``joint_groups``: ``{"hip_roll": [...], "hip_pitch": [...], "knee": [...]}`` lists of
  actuated indices; entry ``i`` of each list is the joint of foot ``feet[i]`` (an optional
  ``joint_feet`` key, 12 foot names, overrides this convention).
- ``domains``: list of ``{"name", "stance": [feet], "t0", "duration", "actuated": [12 bools]}``.
- ``edges``: list of ``{"source", "target", "kind": "impact"|"liftoff", "feet": [...],
  "relabel": bool}``; ``source``/``target`` are domain indices.
- ``relabel``: the left/right mirror ``{"q_perm": [18 ints], "q_sign": [18 floats],
  "u_perm": [12], "u_sign": [12], "foot_perm": [F]}``: ``q_mirrored = q_sign * q[q_perm]``
  (same for ``dq``, ``ddq``), ``u_mirrored = u_sign * u[u_perm]``, and the mirrored force on
  foot ``i`` is the force on foot ``foot_perm[i]`` with ``fy`` negated.  The mirror is an
  involution (applying it twice is the identity).
- ``speed`` (target mean forward speed, m/s), ``mean_speed`` (achieved), ``step_period``
  (duration of the half cycle, ``t[-1] - t[0]``), ``mu`` (friction coefficient),
  ``solver`` (``{"status", "success", "iterations", "wall_time", "cost", ...}``),
  ``transcription``, ``quadhzd_version``, ``created`` (ISO 8601 UTC).
- ``cycle`` (version 2): the hybrid cycle the gait was designed on, the object of
  :meth:`quadhzd.hybrid.GaitCycle.to_dict` --
  ``{"name", "allow_flight", "domains": [{"name", "stance", "motors", "actuated"}],
  "edges": [{"source", "target", "strike", "lift", "relabel", "kind", "feet"}]}`` with
  domains and edges named (not indexed); domain ``v`` of the cycle is ``meta["domains"][v]``
  (same stance feet and motor mask, checked on loading) and ``alpha[v]``.  Read it back with
  :attr:`Gait.cycle`; simulation, analysis and stabilization use it, so a gait of any cycle (not
  only a built-in one) runs.  It is written whenever the cycle is known (always by
  ``optimize`` and ``stabilize``); a file without it (every version-1 file) uses the built-in
  cycle of its ``gait`` name if that cycle matches its domains.
- ``foot_frames`` (version 2): leg -> frame name of the robot model's foot frames, e.g.
  ``{"FL": "FL_foot", ...}`` (the frames the contact points were computed at); keys are
  ``feet``.  Filled from the built-in robot of that name when absent.
- optional: ``effort_limit`` (N m, a number or 12 numbers; plots default to 50).
- the JSON is strict (no NaN/Infinity: non-finite numbers are stored as ``null``); key order is
  kept as written.

Every number in the file must be finite and at most 1e9 in magnitude (``t``, ``q``, ``dq``,
``ddq``, ``u``, ``lam``, ``alpha``, every numeric extra such as ``H0`` or ``x_star``), ``epsilon``
> 0 and <= 1e6, and the numbers of ``meta_json`` in range (``speed``, ``mean_speed`` within
100 m/s, ``mu`` > 0 and <= 10, a literal of at most 30 digits: :mod:`quadhzd.io.numbers`); a
file that breaks this is refused on loading, the message naming the field and the index of its
first bad value.  The grid and the domains must agree: the rows of each domain are one block of
at least two rows, the blocks in cycle order ``0..V-1`` (the edge out of domain ``v`` goes to
``v + 1``, the last back to 0), ``t`` strictly increasing within a block and equal at a
boundary's two rows, and each domain's ``t0`` and ``duration`` those of its block, so that the
durations sum to ``t[-1] - t[0]``.
Before any array is read, the shape and dtype each ``.npy`` member declares in its header are
checked against :data:`MAX_ARRAY_BYTES` (and their sum against :data:`MAX_FILE_BYTES`), so a
small archive that claims a huge array costs nothing to refuse.

Any other array in the archive is an *extra* (e.g. ``xi``, ``H0``, ``eig_before``,
``eig_after``, ``bmi_log_json``): numeric (complex allowed), boolean or string arrays of any
shape, kept in :attr:`Gait.extras` and written back unchanged.

The full cycle is the half cycle followed by its mirror, shifted by ``step_period`` in time
and by the half cycle's forward displacement ``q[-1, 0] - q[0, 0]`` in ``x``
(:meth:`Gait.full_cycle`).
"""

from __future__ import annotations

import datetime
import hashlib
import io
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from .._version import __version__
from ..errors import GaitFileError
from ..model.bezier import bezier, bezier_time, fit_bezier
from .files import ProtectedInput, atomic_write
from .numbers import MAX_MAGNITUDE, NumberError, first_out_of_range, json_loads, parse_number

if TYPE_CHECKING:  # the names of the hints only (CasADi and Pinocchio load with them)
    from ..hybrid import GaitCycle
    from ..model.mirror import Mirror

FORMAT_VERSION = 2  # written; read: SUPPORTED_VERSIONS
SUPPORTED_VERSIONS = (1, 2)
NQ = 18
NU = 12

_SCALARS = {"format_version": "int", "robot": "str", "urdf_sha256": "str", "gait": "str",
            "epsilon": "float", "meta_json": "str"}
_ARRAYS = ("t", "q", "dq", "ddq", "u", "domain", "lam", "alpha")
REQUIRED_FIELDS = tuple(_SCALARS) + _ARRAYS
REQUIRED_META = ("q_names", "actuated", "feet", "joint_groups", "domains", "edges", "relabel",
                 "speed", "mean_speed", "step_period", "mu", "solver", "transcription",
                 "quadhzd_version", "created")
_EXTRA_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# Caps on what a gait file may declare, checked on the .npy headers before reading: the largest
# shipped file (vision60_trot_stable.npz) holds 0.44 MB in all, 115 kB in its largest array;
# a trot at the option bound of 100 nodes per domain would hold about 1.5 MB per (K, 18) array.
MAX_ARRAY_BYTES = 64 * 2**20
MAX_FILE_BYTES = 256 * 2**20
# Ranges of the scalars (far above the shipped gaits': 0.2-0.4 m/s, mu 0.6, epsilon 10-100); the
# CLI's analyze/stabilize take --epsilon up to 1e6
MAX_SPEED = 100.0  # m/s, |speed| and |mean_speed|
MAX_MU = 10.0
MAX_EPSILON = 1e6
MAX_EFFORT = 1e6  # N m


def _fail(src: str, msg: str) -> NoReturn:
    raise GaitFileError(f"{src}: {msg}")


def _real_array(src: str, name: str, value: ArrayLike, kinds: str = "biuf") -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in kinds:
        _fail(src, f"field '{name}' has dtype {arr.dtype}, expected a real number array")
    return arr


def _check_finite(src, name, arr):
    """Every value of ``arr`` finite and at most :data:`~quadhzd.io.numbers.MAX_MAGNITUDE` in
    magnitude; else the field and the index of its first bad value."""
    bad = first_out_of_range(arr)
    if bad is not None:
        idx, value = bad
        where = f" at index [{', '.join(map(str, idx))}]" if idx else ""
        if np.isfinite(value):
            _fail(src, f"field '{name}' has the value {value:.3g}{where}, over the bound of "
                       f"{MAX_MAGNITUDE:g} in magnitude; every number must be finite and at most {MAX_MAGNITUDE:g}")
        _fail(src, f"field '{name}' has a non-finite value ({value}){where}; every number must "
                   "be finite")


def _meta_number(src, where, value, low=None, high=None, above=False):
    """A number of meta_json (:func:`~quadhzd.io.numbers.parse_number`), or a one-line error."""
    try:
        return parse_number(value, low, high, above=above)
    except NumberError as exc:
        _fail(src, f"{where} must be {exc.expected}, got {exc.got}")


def _declared_sizes(src, path):
    """Refuse an archive whose members declare (in their .npy headers) more than
    MAX_ARRAY_BYTES each or MAX_FILE_BYTES in all, before any array is read."""
    import zipfile

    from numpy.lib import format as npformat

    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                name = info.filename.removesuffix(".npy")
                if info.filename.endswith(".npy"):
                    with zf.open(info) as fh:
                        version = npformat.read_magic(fh)
                        read = {(1, 0): npformat.read_array_header_1_0,
                                (2, 0): npformat.read_array_header_2_0}.get(version)
                        if read is None:  # version 3.0 (utf-8 field names): not written by numpy for us
                            _fail(src, f"field '{name}' has .npy format {version[0]}.{version[1]}, "
                                       "expected 1.0 or 2.0")
                        shape, _, dtype = read(fh)
                    size = int(np.prod(shape, dtype=object)) * max(dtype.itemsize, 1)
                else:
                    size = info.file_size
                if size > MAX_ARRAY_BYTES:
                    _fail(src, f"field '{name}' declares {size:,} bytes (shape "
                               f"{shape if info.filename.endswith('.npy') else '?'}), over the cap of "
                               f"{MAX_ARRAY_BYTES:,} bytes per field")
                total += size
                if total > MAX_FILE_BYTES:
                    _fail(src, f"the archive declares over {MAX_FILE_BYTES:,} bytes in all")
    except GaitFileError:
        raise
    except Exception as exc:  # corrupt zip or .npy header: np.load below names it
        if isinstance(exc, (MemoryError, RecursionError)):
            raise
        return


def _check_shape(src, name, arr, expected, label):
    if arr.shape != expected:
        _fail(src, f"field '{name}' has shape {arr.shape}, expected {label}")


def _check_extra(src, name, value):
    if not _EXTRA_NAME.match(name) or name in REQUIRED_FIELDS:
        _fail(src, f"extra field name '{name}' is not allowed (identifier, not a required field)")
    arr = np.asarray(value)
    if arr.dtype.kind not in "biufcUS":
        _fail(src, f"field '{name}' has dtype {arr.dtype} (object/structured arrays not allowed)")
    return arr


def _json_kind(obj):
    return {list: "list", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null"}.get(type(obj), type(obj).__name__)


_STABILIZED = ("H0", "orbit_t", "orbit_q", "orbit_dq", "orbit_ddq", "orbit_domain")  # sim.runs


def _check_stabilized_extras(src, extras, n_domains):
    """The shapes of a stabilized controller's extras (a file holding all of ``_STABILIZED``):
    ``H0`` (V, 12, 18), ``x_star`` (36,), ``xi`` a vector.  Other files' extras may have any
    shape."""
    if not all(k in extras for k in _STABILIZED):
        return
    for name, shape in (("H0", (n_domains, NU, NQ)), ("x_star", (2 * NQ,))):
        if name in extras:
            arr = extras[name]
            if arr.dtype.kind not in "biuf":
                _fail(src, f"field '{name}' has dtype {arr.dtype}, expected a real number array")
            _check_shape(src, name, arr, shape, str(shape))
    if "xi" in extras and (extras["xi"].ndim > 1 or extras["xi"].dtype.kind not in "biuf"):
        _fail(src, f"field 'xi' has dtype {extras['xi'].dtype} and shape {extras['xi'].shape}, "
                   "expected a real vector")


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _finite_json(obj):
    """Strict JSON: non-finite floats (inf, nan) become null."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite_json(v) for v in obj]
    return obj


def _is_perm(values, n):
    try:
        ints = [int(v) for v in values]
    except (TypeError, ValueError):
        return False
    return len(ints) == n and sorted(ints) == list(range(n)) and all(
        float(v) == int(v) for v in values)


def _check_meta(src, meta, n_feet, n_domains):
    """Validate the meta dict's structure; raise a one-line GaitFileError on the first problem."""
    if not isinstance(meta, dict):
        _fail(src, "field 'meta_json' is not a JSON object")
    for key in REQUIRED_META:
        if key not in meta:
            _fail(src, f"field 'meta_json' lacks key '{key}'")

    def names(key, n):
        val = meta[key]
        if not isinstance(val, list) or len(val) != n or not all(isinstance(s, str) for s in val):
            _fail(src, f"meta '{key}' must be a list of {n} strings")

    names("q_names", NQ)
    names("actuated", NU)
    names("feet", n_feet)
    feet = meta["feet"]
    groups = meta["joint_groups"]
    if not isinstance(groups, dict):
        _fail(src, "meta 'joint_groups' must be an object of index lists")
    for gname, idx in groups.items():
        if not isinstance(idx, list) or not all(
                isinstance(i, int) and not isinstance(i, bool) and 0 <= i < NU for i in idx):
            _fail(src, f"meta 'joint_groups.{gname}' must list actuated indices 0..{NU - 1}")
    if "joint_feet" in meta:
        jf = meta["joint_feet"]
        if not isinstance(jf, list) or len(jf) != NU or not all(f in feet for f in jf):
            _fail(src, f"meta 'joint_feet' must list {NU} names from meta 'feet'")
    doms = meta["domains"]
    if not isinstance(doms, list) or len(doms) != n_domains:
        _fail(src, f"meta 'domains' must be a list of {n_domains} domains (alpha has "
                   f"V={n_domains})")
    for v, d in enumerate(doms):
        where = f"meta 'domains[{v}]'"
        if not isinstance(d, dict):
            _fail(src, f"{where} must be an object")
        for key in ("name", "stance", "t0", "duration", "actuated"):
            if key not in d:
                _fail(src, f"{where} lacks key '{key}'")
        if not isinstance(d["stance"], list) or not all(f in feet for f in d["stance"]):
            _fail(src, f"{where}.stance must list names from meta 'feet' {feet}")
        _meta_number(src, f"{where}.duration", d["duration"], 0.0, MAX_MAGNITUDE, above=True)
        _meta_number(src, f"{where}.t0", d["t0"], -MAX_MAGNITUDE, MAX_MAGNITUDE)
        act = d["actuated"]
        if not isinstance(act, list) or len(act) != NU or not all(isinstance(a, bool) for a in act):
            _fail(src, f"{where}.actuated must be a list of {NU} booleans")
    if not isinstance(meta["edges"], list):
        _fail(src, "meta 'edges' must be a list")
    for e, edge in enumerate(meta["edges"]):
        where = f"meta 'edges[{e}]'"
        if not isinstance(edge, dict) or not all(
                k in edge for k in ("source", "target", "kind", "feet", "relabel")):
            _fail(src, f"{where} must have keys source, target, kind, feet, relabel")
        for end in ("source", "target"):
            i = edge[end]
            if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n_domains:
                _fail(src, f"{where}.{end} must be a domain index 0..{n_domains - 1}")
        if edge["kind"] not in ("impact", "liftoff"):
            _fail(src, f"{where}.kind is {edge['kind']!r}, expected 'impact' or 'liftoff'")
        if not isinstance(edge["feet"], list) or not all(f in feet for f in edge["feet"]):
            _fail(src, f"{where}.feet must list names from meta 'feet'")
        if not isinstance(edge["relabel"], bool):
            _fail(src, f"{where}.relabel must be true or false")
    rel = meta["relabel"]
    if not isinstance(rel, dict):
        _fail(src, "meta 'relabel' must be an object")
    for perm, sign, n in (("q_perm", "q_sign", NQ), ("u_perm", "u_sign", NU),
                          ("foot_perm", None, n_feet)):
        if perm not in rel or not _is_perm(rel[perm], n):
            _fail(src, f"meta 'relabel.{perm}' must be a permutation of 0..{n - 1}")
        p = np.asarray(rel[perm], dtype=int)
        if sign is None:
            if not np.array_equal(p[p], np.arange(n)):
                _fail(src, f"meta 'relabel.{perm}' is not an involution")
            continue
        s = rel.get(sign)
        if not isinstance(s, list) or len(s) != n or not all(
                isinstance(x, (int, float)) and x in (-1, 1) for x in s):
            _fail(src, f"meta 'relabel.{sign}' must be a list of {n} signs (+1/-1)")
        s = np.asarray(s, dtype=float)
        if not (np.array_equal(p[p], np.arange(n)) and np.all(s * s[p] == 1)):
            _fail(src, f"meta 'relabel.{perm}'/'{sign}' is not an involution")
    for key in ("speed", "mean_speed"):
        _meta_number(src, f"meta '{key}'", meta[key], -MAX_SPEED, MAX_SPEED)
    _meta_number(src, "meta 'step_period'", meta["step_period"], -MAX_MAGNITUDE, MAX_MAGNITUDE)
    try:
        parse_number(meta["mu"], 0.0, MAX_MU, above=True)
    except NumberError as exc:
        _fail(src, f"meta 'mu' must be a friction coefficient > 0 and <= {MAX_MU:g}, got {exc.got}")
    if "effort_limit" in meta:
        lim = meta["effort_limit"]
        what = f"meta 'effort_limit' (a number or a list of {NU} numbers, N m)"
        if isinstance(lim, list) and len(lim) != NU:
            _fail(src, f"{what} is a list of {len(lim)}")
        for j, x in enumerate(lim if isinstance(lim, list) else [lim]):
            where = what.replace("'effort_limit'", f"'effort_limit'[{j}]") if isinstance(lim, list) else what
            if isinstance(x, str):  # a JSON number, not a string that reads as one
                _fail(src, f"{where} must be a number, got the string {x[:40]!r}")
            _meta_number(src, where, x, 0.0, MAX_EFFORT, above=True)
    if not isinstance(meta["solver"], dict) or not {"status", "success"} <= set(meta["solver"]):
        _fail(src, "meta 'solver' must be an object with at least 'status' and 'success'")
    for key in ("transcription", "quadhzd_version", "created"):
        if not isinstance(meta[key], str):
            _fail(src, f"meta '{key}' must be a string")
    if "foot_frames" in meta:
        ff = meta["foot_frames"]
        if not isinstance(ff, dict) or sorted(ff) != sorted(feet) or not all(
                isinstance(v, str) and v for v in ff.values()):
            _fail(src, f"meta 'foot_frames' must map each of meta 'feet' {feet} to a frame name")


def _rows(a, b):
    return f"row {a}" if a == b else f"rows {a}-{b}"


def _check_grid(src, t, domain, meta):
    """The time grid and the domains agree: each domain's rows are one block of at least two rows
    (both endpoints), the blocks in cycle order 0, 1, ..., V-1 (the edge out of domain v goes to
    v + 1, the last back to 0), time strictly increasing within a block (equal only at a
    boundary's two rows), and each domain's ``t0`` and ``duration`` those of its block, so that
    the durations sum to ``t[-1] - t[0]``."""
    doms = meta["domains"]
    n = len(doms)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(domain) != 0) + 1))
    ends = np.concatenate((starts[1:] - 1, [domain.size - 1]))
    order = [int(domain[i]) for i in starts]
    for k, v in enumerate(order):
        if v in order[:k]:
            first = order.index(v)
            _fail(src, f"field 'domain': domain {v} has two blocks of rows ({_rows(starts[first], ends[first])} "
                       f"and {_rows(starts[k], ends[k])}); expected the rows of each domain together")
    for k, v in enumerate(order):
        if v != k:
            if k < n and k not in order:
                _fail(src, f"field 'domain': domain {k} has no rows; expected every domain of meta 'domains' "
                           f"with at least two rows, in cycle order 0..{n - 1}")
            _fail(src, f"field 'domain': domain {v} comes where domain {k} should ({_rows(starts[k], ends[k])}); "
                       f"expected the domains in cycle order 0..{n - 1}")
    if len(order) < n:
        _fail(src, f"field 'domain': domain {len(order)} has no rows; expected every domain of meta 'domains' "
                   f"with at least two rows, in cycle order 0..{n - 1}")
    for e, edge in enumerate(meta["edges"]):
        if edge["target"] != (edge["source"] + 1) % n:
            _fail(src, f"meta 'edges[{e}]' goes from domain {edge['source']} to {edge['target']}; expected "
                       f"{(edge['source'] + 1) % n}, the next domain of the cycle")
    for v, (a, b) in enumerate(zip(starts, ends)):
        if b == a:
            _fail(src, f"field 'domain': domain {v} has one row ({a}); expected at least two (its endpoints)")
    tol = 1e-9 * max(1.0, float(np.abs(t).max()))
    for v, (a, b) in enumerate(zip(starts, ends)):
        dt = np.diff(t[a:b + 1])
        if (dt <= 0).any():
            i = a + int(np.flatnonzero(dt <= 0)[0])
            _fail(src, f"field 't': t[{i}] = {t[i]:.6g} and t[{i + 1}] = {t[i + 1]:.6g} inside domain {v}; "
                       "expected time strictly increasing within a domain")
        span = float(t[b] - t[a])
        if abs(float(doms[v]["duration"]) - span) > tol:
            _fail(src, f"meta 'domains[{v}]'.duration {doms[v]['duration']:.6g} s differs from its rows' time "
                       f"span t[{b}] - t[{a}] = {span:.6g} s; expected the durations to sum to the time grid")
        if abs(float(doms[v]["t0"]) - float(t[a])) > tol:
            _fail(src, f"meta 'domains[{v}]'.t0 {doms[v]['t0']:.6g} s differs from its first row's time "
                       f"t[{a}] = {float(t[a]):.6g} s")
        if v + 1 < len(starts) and t[starts[v + 1]] != t[b]:
            _fail(src, f"field 't': t[{b}] = {t[b]:.6g} ends domain {v} but domain {v + 1} starts at "
                       f"t[{b + 1}] = {t[b + 1]:.6g}; expected a boundary's two rows at one time")


def _parse_cycle(src, data):
    """The :class:`~quadhzd.hybrid.GaitCycle` of meta ``cycle`` (GaitFileError naming the file)."""
    from ..hybrid import GaitCycle  # CasADi and Pinocchio: a gait file loads without them

    try:
        return GaitCycle.from_dict(data)
    except ValueError as exc:  # CycleError
        _fail(src, f"meta 'cycle': {exc}")


def _cycle_mismatch(cycle, meta):
    """Why ``cycle`` does not describe meta ``domains`` (count, stance, motor masks), or None."""
    doms = meta["domains"]
    if len(cycle.domains) != len(doms):
        return f"has {len(cycle.domains)} domains, the file {len(doms)}"
    for v, (d, md) in enumerate(zip(cycle.domains, doms)):
        if sorted(d.stance) != sorted(md["stance"]):
            return (f"domain {v} ({d.name}) stands on {list(d.stance)}, meta 'domains[{v}]' on "
                    f"{md['stance']}")
        if d.motor_mask().tolist() != list(md["actuated"]):
            return f"domain {v} ({d.name}) has other motors on than meta 'domains[{v}].actuated'"
    return None


def _check_cycle(src, meta, gait_name):
    """Validate meta ``cycle`` against meta ``domains``; a file without one (format 1) gets the
    built-in cycle of its gait name when that cycle matches its domains."""
    if "cycle" in meta:
        why = _cycle_mismatch(_parse_cycle(src, meta["cycle"]), meta)
        if why:
            _fail(src, f"meta 'cycle' {why}")
        return
    from ..hybrid import GAITS, builtin_cycle  # CasADi and Pinocchio: a gait file loads without them

    if gait_name in GAITS:
        cycle = builtin_cycle(gait_name)
        if _cycle_mismatch(cycle, meta) is None:
            meta["cycle"] = cycle.to_dict()


def _default_foot_frames(meta, robot):
    """The foot frames of a built-in robot of that name (for a file that does not store them)."""
    if "foot_frames" in meta:
        return
    from ..model.robot import BUILTINS  # Pinocchio: a gait file loads without it

    spec = BUILTINS.get(robot)
    if spec is not None and sorted(spec.feet) == sorted(meta["feet"]):
        meta["foot_frames"] = {f: spec.feet[f] for f in meta["feet"]}


class Gait:
    """One designed half cycle of a periodic HZD gait (see the module docstring for the format).

    Build it from arrays and a ``meta`` dict; ``step_period``, ``mean_speed``, ``created`` and
    ``quadhzd_version`` are filled in when missing.  The arrays and meta are validated exactly as
    on :meth:`load`, raising :class:`~quadhzd.errors.GaitFileError`.
    """

    # the half cycle's K rows (set and checked on construction)
    t: np.ndarray  # (K,) time [s], non-decreasing
    q: np.ndarray  # (K, nq) configuration
    dq: np.ndarray  # (K, nq)
    ddq: np.ndarray  # (K, nq)
    u: np.ndarray  # (K, nu) motor torques [N m]
    domain: np.ndarray  # (K,) domain index of each row
    lam: np.ndarray  # (K, 3 x feet) contact forces [N]
    alpha: np.ndarray  # (V, nu, M+1) Bezier coefficients of the outputs per domain
    epsilon: float  # the IO law's output gain
    meta: dict[str, Any]  # the rest of the design, plain JSON (see the module doc)
    extras: dict[str, np.ndarray]  # any other array of the file (e.g. the stabilized controller's)

    def __init__(self, *, robot: str, gait: str, t: ArrayLike, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike,
                 u: ArrayLike, domain: ArrayLike, lam: ArrayLike, alpha: ArrayLike, epsilon: ArrayLike,
                 meta: Mapping[str, Any], urdf_sha256: str = "", extras: Mapping[str, ArrayLike] | None = None,
                 _source: str = "<Gait>", _version: int = FORMAT_VERSION) -> None:
        src = _source
        self.source = src
        self.source_sha256: str | None = None  # sha256 of the bytes Gait.load parsed (None: not loaded)
        self.format_version = int(_version)  # of the file read; a new gait is written as 2
        self.robot = str(robot)
        self.urdf_sha256 = str(urdf_sha256)
        self.gait = str(gait)
        self.t = _real_array(src, "t", t).astype(float)
        if self.t.ndim != 1 or self.t.size < 2:
            _fail(src, f"field 't' has shape {self.t.shape}, expected (K,) with K >= 2")
        k = self.t.size
        _check_finite(src, "t", self.t)
        if np.any(np.diff(self.t) < 0):
            i = int(np.flatnonzero(np.diff(self.t) < 0)[0])
            _fail(src, f"field 't' must be finite and non-decreasing (t[{i}] > t[{i + 1}])")
        for name, val, ncol in (("q", q, NQ), ("dq", dq, NQ), ("ddq", ddq, NQ), ("u", u, NU)):
            arr = _real_array(src, name, val).astype(float)
            _check_shape(src, name, arr, (k, ncol), f"(K={k}, {ncol})")
            _check_finite(src, name, arr)
            setattr(self, name, arr)
        dom = _real_array(src, "domain", domain, "biu")
        _check_shape(src, "domain", dom, (k,), f"(K={k},)")
        self.domain = dom.astype(np.int64)
        lam = _real_array(src, "lam", lam).astype(float)
        if lam.ndim != 2 or lam.shape[0] != k or lam.shape[1] % 3 or lam.shape[1] == 0:
            _fail(src, f"field 'lam' has shape {lam.shape}, expected (K={k}, 3*feet)")
        _check_finite(src, "lam", lam)
        self.lam = lam
        alpha = _real_array(src, "alpha", alpha).astype(float)
        if alpha.ndim != 3 or alpha.shape[0] < 1 or alpha.shape[1] != NU or alpha.shape[2] < 1:
            _fail(src, f"field 'alpha' has shape {alpha.shape}, expected (V, {NU}, M+1)")
        from ..hybrid.cycle import MAX_DOMAINS  # CasADi and Pinocchio: a gait file loads without them

        if alpha.shape[0] > MAX_DOMAINS:
            _fail(src, f"field 'alpha' has V={alpha.shape[0]} domains; a cycle has at most {MAX_DOMAINS}")
        _check_finite(src, "alpha", alpha)
        self.alpha = alpha
        eps = _real_array(src, "epsilon", epsilon)
        if eps.shape != ():
            _fail(src, f"field 'epsilon' has shape {eps.shape}, expected a scalar")
        try:
            self.epsilon = parse_number(eps.item(), 0.0, MAX_EPSILON, above=True)
        except NumberError as exc:
            _fail(src, f"field 'epsilon' is {exc.got}, expected {exc.expected}")
        n_dom = alpha.shape[0]
        if self.domain.min() < 0 or self.domain.max() >= n_dom:
            _fail(src, f"field 'domain' has indices outside 0..{n_dom - 1}")
        if not isinstance(meta, Mapping):
            _fail(src, f"field 'meta_json' is a JSON {_json_kind(meta)}, expected a JSON object")
        try:  # normalise to plain JSON types so that a saved-and-loaded meta compares equal
            plain: dict[str, Any] = _finite_json(json_loads(json.dumps(dict(meta), default=_json_default)))
        except NumberError as exc:
            _fail(src, f"field 'meta_json': {exc}")
        except (TypeError, ValueError) as exc:
            _fail(src, f"field 'meta_json' cannot be written as JSON ({exc})")
        plain.setdefault("step_period", float(self.t[-1] - self.t[0]))
        if "mean_speed" not in plain:
            span = float(self.t[-1] - self.t[0])
            plain["mean_speed"] = float(self.q[-1, 0] - self.q[0, 0]) / span if span > 0 else 0.0
        plain.setdefault("created", datetime.datetime.now(datetime.UTC)
                         .isoformat(timespec="seconds"))
        if "quadhzd_version" not in plain:
            plain["quadhzd_version"] = __version__
        _check_meta(src, plain, self.lam.shape[1] // 3, n_dom)
        _check_grid(src, self.t, self.domain, plain)
        _check_cycle(src, plain, self.gait)
        _default_foot_frames(plain, self.robot)
        span = float(self.t[-1] - self.t[0])
        if abs(plain["step_period"] - span) > 1e-9 * max(1.0, abs(float(self.t[-1]))):
            _fail(src, f"meta 'step_period' {plain['step_period']:g} differs from t[-1] - t[0] "
                       f"= {span:g}")
        self.meta = plain
        self.extras = {}
        for name, val in (extras or {}).items():
            self.extras[name] = _check_extra(src, name, val)
            _check_finite(src, name, self.extras[name])
        _check_stabilized_extras(src, self.extras, n_dom)

    # ------------------------------------------------------------------ file I/O
    def _fields(self):
        fields = {
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "robot": np.array(self.robot), "urdf_sha256": np.array(self.urdf_sha256),
            "gait": np.array(self.gait), "t": self.t, "q": self.q, "dq": self.dq,
            "ddq": self.ddq, "u": self.u, "domain": self.domain, "lam": self.lam,
            "alpha": self.alpha, "epsilon": np.array(self.epsilon, dtype=float),
            "meta_json": np.array(json.dumps(self.meta, allow_nan=False)),  # key order kept
        }
        fields.update(self.extras)
        return fields

    def save(self, path: str | os.PathLike) -> Path:
        """Write the gait to ``path`` atomically (temporary file in the same folder, then
        ``os.replace``); returns the path.  On any error the previous file is left intact."""
        path = Path(path)
        fields = self._fields()
        if path.is_dir():
            _fail(str(path), "is a directory; cannot write a gait file there")
        try:
            atomic_write(path, lambda fh: np.savez(fh, allow_pickle=False, **fields))
        except (FileNotFoundError, NotADirectoryError, PermissionError) as exc:
            if isinstance(exc, ProtectedInput):
                raise
            _fail(str(path), f"cannot write here ({exc.strerror or type(exc).__name__})")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Gait:
        """Read and validate a gait file; raise a one-line GaitFileError on any problem."""
        src = str(path)
        path = Path(path)
        if not path.exists():
            _fail(src, "no such file")
        if path.is_dir():
            _fail(src, "is a directory, not a gait file")
        if not path.is_file():
            _fail(src, "is not a regular file (a FIFO, device or socket), not a gait file")
        # the file is read once, into memory: what is parsed is what source_sha256 hashes, even
        # if the file is replaced while the command runs
        try:
            with open(path, "rb") as fh:
                size = os.fstat(fh.fileno()).st_size
                if size > MAX_FILE_BYTES:
                    _fail(src, f"is {size:,} bytes, over the cap of {MAX_FILE_BYTES:,} bytes")
                raw = fh.read(MAX_FILE_BYTES + 1)
        except OSError as exc:
            _fail(src, f"cannot be read ({exc.strerror or type(exc).__name__})")
        if len(raw) > MAX_FILE_BYTES:  # grew while it was read
            _fail(src, f"is over the cap of {MAX_FILE_BYTES:,} bytes")
        magic = raw[:6]
        if magic == b"\x93NUMPY":
            _fail(src, "is a single .npy array, not an .npz gait file")
        if not magic.startswith(b"PK"):
            _fail(src, "is not an .npz archive (no zip header)")
        _declared_sizes(src, io.BytesIO(raw))
        try:
            archive = np.load(io.BytesIO(raw), allow_pickle=False)
        except Exception as exc:  # truncated (no central directory) or corrupt zip
            first = str(exc).splitlines()[0] if str(exc) else ""
            _fail(src, f"truncated or corrupt .npz archive ({type(exc).__name__}: {first})")
        if not isinstance(archive, np.lib.npyio.NpzFile):
            _fail(src, "is a single .npy array, not an .npz gait file")
        with archive:
            data = {}
            for name in archive.files:
                try:
                    data[name] = archive[name]
                except ValueError as exc:
                    if "pickle" in str(exc) or "Object arrays" in str(exc):
                        _fail(src, f"field '{name}' is an object array (not allowed)")
                    _fail(src, f"field '{name}' cannot be read ({str(exc).splitlines()[0]})")
                except Exception as exc:  # BadZipFile, zlib/CRC errors, EOFError, OSError
                    _fail(src, f"field '{name}' cannot be read ({type(exc).__name__}; "
                               "truncated or corrupt file?)")
        if "format_version" not in data:
            _fail(src, "field 'format_version' is missing (not a quadhzd gait file?)")
        ver = data["format_version"]
        if ver.shape != () or ver.dtype.kind not in "iu":
            _fail(src, f"field 'format_version' must be an integer scalar, got {ver.dtype} "
                       f"{ver.shape}")
        if int(ver) not in SUPPORTED_VERSIONS:
            _fail(src, f"format_version {int(ver)} is not supported (this quadhzd reads "
                       f"{' and '.join(map(str, SUPPORTED_VERSIONS))})")
        for name in REQUIRED_FIELDS:
            if name not in data:
                _fail(src, f"field '{name}' is missing")
        for name, kind in _SCALARS.items():
            arr = data[name]
            ok = {"int": "iu", "str": "U", "float": "iuf"}[kind]
            if arr.shape != () or arr.dtype.kind not in ok:
                _fail(src, f"field '{name}' must be a {kind} scalar, got {arr.dtype} {arr.shape}")
        try:
            meta = json_loads(str(data["meta_json"]))
        except NumberError as exc:
            _fail(src, f"field 'meta_json': {exc}")
        except json.JSONDecodeError as exc:
            _fail(src, f"field 'meta_json' is not valid JSON ({exc.msg} at char {exc.pos})")
        except RecursionError:
            _fail(src, "field 'meta_json' is nested too deeply")
        extras = {n: a for n, a in data.items() if n not in REQUIRED_FIELDS}
        gait = cls(robot=str(data["robot"]), gait=str(data["gait"]),
                   urdf_sha256=str(data["urdf_sha256"]), t=data["t"], q=data["q"],
                   dq=data["dq"], ddq=data["ddq"], u=data["u"], domain=data["domain"],
                   lam=data["lam"], alpha=data["alpha"], epsilon=data["epsilon"], meta=meta,
                   extras=extras, _source=src, _version=int(ver))
        gait.source_sha256 = hashlib.sha256(raw).hexdigest()
        return gait

    # ------------------------------------------------------------------ convenience
    @property
    def cycle(self) -> GaitCycle:
        """The gait's :class:`~quadhzd.hybrid.GaitCycle`: meta ``cycle`` (format 2), or for a
        file that stores none (format 1) the built-in cycle of its gait name.  Raises
        :class:`~quadhzd.errors.GaitFileError` if there is neither (the name is not a built-in
        gait, or the built-in cycle does not match the file's domains)."""
        if "cycle" not in self.meta:
            from ..hybrid import GAITS  # CasADi and Pinocchio: a gait file loads without them

            why = ("its gait name is not a built-in gait (" + ", ".join(GAITS) + ")"
                   if self.gait not in GAITS else
                   f"the built-in {self.gait} cycle does not match its domains")
            _fail(self.source, f"stores no cycle (meta 'cycle') and {why}")
        return _parse_cycle(self.source, self.meta["cycle"])

    @property
    def foot_frames(self) -> dict[str, str] | None:
        """Leg -> foot frame name of the robot model the gait was designed on (meta
        ``foot_frames``; for a file without them, a built-in robot's), or None."""
        ff = self.meta.get("foot_frames")
        return None if ff is None else dict(ff)

    @property
    def feet(self) -> list[str]:
        return list(self.meta["feet"])

    @property
    def step_period(self) -> float:
        return float(self.meta["step_period"])

    @property
    def success(self) -> bool:
        return bool(self.meta["solver"].get("success", False))

    @property
    def law(self) -> str | None:
        """The feedback law this file's controller is certified for (``"io"``, ``"vc"``,
        ``"vc+ff"``, ``"pd"``): ``meta["law"]`` of a file whose ``meta["stability"]`` is not marked unstable,
        or ``"io"`` for a stabilized file that predates the field (the stabilizer certified the
        IO law only); None for a file that certifies nothing."""
        st = self.meta.get("stability")
        if not isinstance(st, dict) or st.get("stable") is False:
            return None  # e.g. a --save-failed file: not converged, or worse in physics
        law = self.meta.get("law")
        if law in ("io", "vc", "vc+ff", "pd"):
            return law
        return "io" if "H0" in self.extras else None

    def stance(self) -> np.ndarray:
        """(K, F) bool: which feet stand in each row (from the row's domain)."""
        feet = self.feet
        table = np.array([[f in d["stance"] for f in feet] for d in self.meta["domains"]])
        return table[self.domain]

    def actuated_q_columns(self) -> list[int]:
        """Column of ``q`` holding each actuated joint (by name, else ``6 + j``)."""
        names = self.meta["q_names"]
        act = self.meta["actuated"]
        if all(a in names for a in act):
            return [names.index(a) for a in act]
        return list(range(6, 6 + NU))

    @property
    def mirror(self) -> Mirror:
        """The file's left/right mirror (:class:`quadhzd.model.mirror.Mirror` of ``meta["relabel"]``)."""
        from ..model.mirror import Mirror  # CasADi: a gait file loads without it

        return Mirror.from_dict(self.meta["relabel"])

    def mirror_q(self, q: ArrayLike) -> np.ndarray:
        """Left/right mirror of configurations (or velocities) ``q`` (..., 18)."""
        return self.mirror.q(q)

    def mirror_u(self, u: ArrayLike) -> np.ndarray:
        return self.mirror.u(u)

    def mirror_lam(self, lam: ArrayLike) -> np.ndarray:
        """Mirrored contact forces: foot ``i`` gets foot ``foot_perm[i]``'s force, fy negated."""
        return self.mirror.forces(lam)

    def mirror_stance(self, stance: ArrayLike) -> np.ndarray:
        return self.mirror.stance(stance)

    def full_cycle(self, n_half: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
        """(t, q, dq, u, lam, domain) for ``n_half`` half cycles, ``n_half * K`` rows.

        Odd halves are the mirror of the designed half; half ``h`` is shifted by
        ``h * step_period`` in time and ``h * (q[-1, 0] - q[0, 0])`` in x.  ``domain`` is the
        designed domain index of each row (see :meth:`full_cycle_stance` for stance feet).
        """
        if int(n_half) < 1:
            raise ValueError(f"n_half must be >= 1, got {n_half}")
        n_half = int(n_half)
        dx = self.q[-1, 0] - self.q[0, 0]
        mirrored = (self.mirror_q(self.q), self.mirror_q(self.dq), self.mirror_u(self.u),
                    self.mirror_lam(self.lam))
        halves = [mirrored if h % 2 else (self.q, self.dq, self.u, self.lam) for h in range(n_half)]
        q, dq, u, lam = (np.concatenate(arrs) for arrs in zip(*halves))  # concatenate copies
        shift = np.repeat(np.arange(n_half), self.t.size)
        q[:, 0] += shift * dx
        t = np.tile(self.t, n_half) + shift * self.step_period
        return t, q, dq, u, lam, np.tile(self.domain, n_half)

    def full_cycle_stance(self, n_half: int = 2) -> np.ndarray:
        """(n_half*K, F) bool stance feet of :meth:`full_cycle` rows (mirrored in odd halves)."""
        st = self.stance()
        return np.concatenate([self.mirror_stance(st) if h % 2 else st for h in range(n_half)])

    def desired_outputs(self, t_local: ArrayLike, domain_index: int, derivatives: bool = False
                        ) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired actuated-joint outputs B_v at local time ``t_local`` (from the domain start).

        Returns (12,) for a scalar time or (n, 12) for an array; with ``derivatives=True`` the
        tuple (B, dB/dt, d2B/dt2).
        """
        v = int(domain_index)
        if not 0 <= v < self.alpha.shape[0]:
            raise IndexError(f"domain_index {v} outside 0..{self.alpha.shape[0] - 1}")
        t_local = np.asarray(t_local, dtype=float)
        tt = t_local[..., None] if t_local.ndim else t_local
        duration = float(self.meta["domains"][v]["duration"])
        if derivatives:
            return bezier_time(self.alpha[v], tt, duration)
        return bezier(self.alpha[v], tt / duration)

    def summary(self) -> str:
        """Readable multi-line summary (``quadhzd info FILE``)."""
        m = self.meta
        sol = m["solver"]
        lines = [f"gait {self.gait!r} on robot {self.robot!r} (urdf sha256 "
                 f"{self.urdf_sha256[:12] or '-'}), format {self.format_version}, "
                 f"quadhzd {m['quadhzd_version']}, created {m['created']}"]
        lines.append(f"half cycle: {len(m['domains'])} domains, step period "
                     f"{self.step_period:.4g} s, {self.t.size} rows, Bezier degree "
                     f"{self.alpha.shape[2] - 1}, epsilon {self.epsilon:g}, cycle "
                     + (repr(m["cycle"].get("name")) if "cycle" in m else "none stored"))
        for v, d in enumerate(m["domains"]):
            lines.append(f"  D{v} {d['name']:<12} stance {'+'.join(d['stance']) or 'none':<12} "
                         f"t0 {d['t0']:.4g} s  duration {d['duration']:.4g} s")
        for e in m["edges"]:
            lines.append(f"  edge D{e['source']} -> D{e['target']}: {e['kind']} "
                         f"{'+'.join(e['feet'])}{' (relabel)' if e['relabel'] else ''}")
        lines.append(f"speed: target {m['speed']:.4g} m/s, mean {m['mean_speed']:.4g} m/s; "
                     f"mu {m['mu']:g}; transcription {m['transcription']}")
        def fmt(key, f):
            return (f"{sol[key]:{f}}" if isinstance(sol.get(key), (int, float))
                       else str(sol.get(key, "-")))
        lines.append(f"solver: status {sol['status']}, success {bool(sol['success'])}, "
                     f"iterations {fmt('iterations', 'd')}, wall time {fmt('wall_time', '.3g')} s,"
                     f" cost {fmt('cost', '.6g')}")
        groups = m["joint_groups"]
        if groups:
            parts = [f"{g.replace('_', ' ')} {np.abs(self.u[:, idx]).max():.3g}"
                     for g, idx in groups.items() if idx]
            lines.append("max |u| [N m]: " + ", ".join(parts))
        fn, ratio = self.normal_force_and_friction_ratio()
        if np.any(np.isfinite(fn)):
            lines.append(f"contact: min normal force {np.nanmin(fn):.4g} N, max |f_t|/f_n "
                         f"{np.nanmax(ratio):.3g} (mu {m['mu']:g})")
        else:
            lines.append("contact: no stance rows")
        if self.extras:
            desc = [f"{n} {a.dtype}{list(a.shape)}" for n, a in sorted(self.extras.items())]
            lines.append("extras: " + ", ".join(desc))
        else:
            lines.append("extras: none")
        return "\n".join(lines)

    def normal_force_and_friction_ratio(self, lam: ArrayLike | None = None, stance: ArrayLike | None = None
                                        ) -> tuple[np.ndarray, np.ndarray]:
        """(K, F) normal force f_n and |f_t| / f_n (:func:`friction_ratio`).  Defaults to the
        designed half cycle."""
        lam = self.lam if lam is None else lam
        stance = self.stance() if stance is None else stance
        return friction_ratio(lam, stance)

    def __repr__(self) -> str:
        return (f"Gait({self.gait!r}, robot={self.robot!r}, K={self.t.size}, "
                f"V={self.alpha.shape[0]}, step_period={self.step_period:.4g})")


UNLOADED = 1e-6  # a stance force below this fraction of the largest one is a foot lifting off


def friction_ratio(lam, stance):
    """(K, F) normal force f_n (NaN where the foot swings) and |f_t| / f_n, NaN where the foot
    swings or is unloading: at a designed lift-off both force components vanish and their ratio
    (e.g. 1e-10 N over 1e-33 N) says nothing about friction, so it is left out below
    :data:`UNLOADED` times the largest normal force of the run."""
    f = np.asarray(lam, float).reshape(len(lam), -1, 3)
    stance = np.asarray(stance, bool)
    fn = np.where(stance, f[:, :, 2], np.nan)
    floor = UNLOADED * (np.nanmax(fn) if np.any(stance) else 0.0)
    ft = np.hypot(f[:, :, 0], f[:, :, 1])
    loaded = stance & (f[:, :, 2] > max(floor, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(loaded, ft / f[:, :, 2], np.nan)
    return fn, ratio


def contact_summary(lam, stance):
    """(min normal force over the stance samples, max friction ratio over the loaded ones): the
    ``meta["summary"]`` entries of a gait (0 and 0 without stance samples)."""
    fn, ratio = friction_ratio(lam, stance)
    has = np.isfinite(fn)
    return (float(np.nanmin(fn)) if has.any() else 0.0,
            float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 0.0)


def example_gait(n_per_domain=11, speed=0.5, step_period=0.3, degree=5):
    """A small synthetic 2-domain trot (sinusoidal joints) with every field of the format.

    It is *not* a dynamically consistent gait: it exists so tests, examples and plots can run
    without a solver.  Domain 0 stands on FL+RR; the FR+RL impact starts domain 1 (all four
    feet); the FL+RR lift-off with relabeling closes the half cycle.
    """
    feet = ["FL", "FR", "RL", "RR"]
    groups = ["hip_roll", "hip_pitch", "knee"]
    actuated = [f"{f}_{g}" for f in feet for g in groups]
    half = step_period / 2
    t = np.concatenate([np.linspace(0.0, half, n_per_domain),
                        np.linspace(half, step_period, n_per_domain)])
    domain = np.repeat([0, 1], n_per_domain)
    w = np.pi / step_period
    phase = {"FL": 0.0, "FR": np.pi, "RL": np.pi, "RR": 0.0}
    side = {"FL": 1.0, "FR": -1.0, "RL": 1.0, "RR": -1.0}
    centre = {"hip_roll": 0.05, "hip_pitch": 0.787, "knee": 1.527}  # Vision 60 at 0.40 m
    amp = {"hip_roll": 0.03, "hip_pitch": 0.25, "knee": 0.3}

    def state(tt):
        cols = [speed * tt, 0.01 * np.sin(w * tt), 0.40 + 0.01 * np.cos(2 * w * tt),
                0 * tt, 0.02 * np.sin(2 * w * tt), 0.02 * np.sin(w * tt)]
        for f in feet:
            for g in groups:
                val = centre[g] + amp[g] * np.sin(w * tt + phase[f])
                cols.append(side[f] * val if g == "hip_roll" else val)
        return np.stack(cols, axis=-1)

    h = 1e-5
    q = state(t)
    dq = (state(t + h) - state(t - h)) / (2 * h)
    ddq = (state(t + h) - 2 * q + state(t - h)) / h**2
    dq[n_per_domain, 6:] *= 0.9  # the impact row: post-impact joint velocities jump
    u = np.stack([(8.0 if j % 3 == 0 else 25.0) * np.sin(w * t + j) for j in range(NU)], axis=1)
    stance_sets = [["FL", "RR"], feet]
    lam = np.zeros((t.size, 3 * len(feet)))
    for k, v in enumerate(domain):
        st = stance_sets[v]
        for i, f in enumerate(feet):
            if f in st:
                fz = 26.3 * 9.81 / len(st) * (1 + 0.2 * np.sin(2 * w * t[k] + i))
                lam[k, 3 * i:3 * i + 3] = [0.1 * fz * np.cos(w * t[k]), 0.05 * side[f] * fz, fz]
    alpha = np.stack([fit_bezier((t[domain == v] - t[domain == v][0]) / half,
                                 q[domain == v][:, 6:], degree) for v in (0, 1)])
    from ..hybrid import Domain, Edge, GaitCycle  # CasADi and Pinocchio: a gait file loads without them

    cycle = GaitCycle("example", (Domain("diag", ("FL", "RR"), (True,) * NU),
                                  Domain("quad", tuple(feet), tuple(
                                      not (g == "hip_pitch" and f in ("RL", "RR"))
                                      for f in feet for g in groups))),
                      (Edge("diag", "quad", strike=("FR", "RL")),
                       Edge("quad", "diag", lift=("FL", "RR"), relabel=True)))
    swap = [1, 0, 3, 2]
    q_perm = list(range(6)) + [6 + 3 * swap[i // 3] + i % 3 for i in range(NU)]
    u_perm = [3 * swap[i // 3] + i % 3 for i in range(NU)]
    u_sign = [-1.0 if i % 3 == 0 else 1.0 for i in range(NU)]
    meta = {
        "q_names": ["base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll"]
        + actuated,
        "actuated": actuated, "feet": feet,
        "joint_groups": {g: [3 * i + n for i in range(4)] for n, g in enumerate(groups)},
        "domains": [{"name": "diag", "stance": stance_sets[0], "t0": 0.0, "duration": half,
                     "actuated": [True] * NU},
                    {"name": "quad", "stance": stance_sets[1], "t0": half, "duration": half,
                     "actuated": [not (g == "hip_pitch" and f in ("RL", "RR"))
                                  for f in feet for g in groups]}],
        "edges": [{"source": 0, "target": 1, "kind": "impact", "feet": ["FR", "RL"],
                   "relabel": False},
                  {"source": 1, "target": 0, "kind": "liftoff", "feet": ["FL", "RR"],
                   "relabel": True}],
        "relabel": {"q_perm": q_perm,
                    "q_sign": [1.0, -1.0, 1.0, -1.0, 1.0, -1.0] + u_sign,
                    "u_perm": u_perm, "u_sign": u_sign, "foot_perm": swap},
        "speed": speed, "mu": 0.6, "transcription": "synthetic",
        "solver": {"status": "synthetic", "success": True, "iterations": 0, "wall_time": 0.0,
                   "cost": float(np.sum(u**2))},
        "cycle": cycle.to_dict(), "foot_frames": {f: f"{f}_foot" for f in feet},
    }
    return Gait(robot="vision60", gait="trot", urdf_sha256="0" * 64, t=t, q=q, dq=dq, ddq=ddq,
                u=u, domain=domain, lam=lam, alpha=alpha, epsilon=10.0, meta=meta)
