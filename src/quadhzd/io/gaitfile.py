"""The gait result file: a versioned ``.npz`` that any tool can read with numpy alone.

A :class:`Gait` holds one designed periodic gait (one *half* cycle; the second half is the
left/right mirror of the first) as a frozen object of typed parts, and owns :meth:`Gait.save` /
:meth:`Gait.load`:

* the arrays ``t``, ``q``, ``dq``, ``ddq``, ``u``, ``domain``, ``lam``, ``alpha`` and the output
  gain ``epsilon``; ``durations`` of the domains;
* ``layout`` (:class:`~quadhzd.io.parts.Layout`: the robot's coordinates by name, hence the
  sizes ``nq``, ``nu`` and the feet), ``cycle`` (:class:`~quadhzd.hybrid.GaitCycle`), ``mirror``
  (:class:`~quadhzd.model.mirror.Mirror`);
* ``solve`` (:class:`~quadhzd.io.parts.SolveInfo`: the problem and the solve),
  ``controller`` (:class:`~quadhzd.io.parts.StabilizedController` or None: what a stabilizer
  wrote), ``provenance`` (:class:`~quadhzd.io.parts.Provenance`);
* ``other`` (the keys of an older file that no part holds) and ``extra_arrays`` (any other array
  of the file), kept and written back.

A gait of another content is another gait: ``dataclasses.replace(gait, solve=...)``.  Reading a
gait file without quadhzd::

    import json, numpy as np
    with np.load("trot.npz", allow_pickle=False) as f:
        t, q, u = f["t"], f["q"], f["u"]
        meta = json.loads(str(f["meta_json"]))   # meta["solve"]["cost"], meta["layout"]["q_names"]

Format, version 3
-----------------
An uncompressed ``.npz`` archive (``numpy.savez``) with no object arrays, so
``np.load(path, allow_pickle=False)`` reads it.  ``K`` is the number of rows (time samples),
``V`` the number of domains of the half cycle, ``M`` the Bezier degree, ``nq`` the number of
coordinates (the length of ``layout.q_names``: 18 for the built-in robots, six for the floating
base and 12 joints), ``nu`` of motors (``layout.actuated``), ``F`` of feet (``layout.feet``).
The sizes are the robot's: a gait of any robot :func:`quadhzd.model.robot.load_robot` loads
stores its own.  Each domain's block of rows includes both of its endpoints, so the rows at a
domain boundary appear twice; at an impact the two rows differ in ``dq`` (pre- and post-impact
velocity), at a lift-off they are equal.

=================  ===============  ==========================================================
field              dtype, shape     meaning
=================  ===============  ==========================================================
``format_version`` int, ()          ``3`` (``1`` and ``2`` are read too)
``robot``          str, ()          robot name, e.g. ``"vision60"``
``urdf_sha256``    str, ()          sha256 (hex) of the URDF the gait was designed on
``gait``           str, ()          gait name, e.g. ``"trot"``
``t``              float, (K,)      time [s], strictly increasing within a domain
``q``              float, (K, nq)   x, y, z [m], yaw, pitch, roll [rad], the joints [rad]
``dq``             float, (K, nq)   time derivative of ``q``
``ddq``            float, (K, nq)   second time derivative of ``q``
``u``              float, (K, nu)   motor torques [N m] in ``layout.actuated`` order
``domain``         int, (K,)        index into ``cycle.domains`` of the row's domain
``lam``            float, (K, 3F)   contact forces [N], foot-major in ``layout.feet`` order,
                                    (fx, fy, fz) in the world frame; zeros for swing feet
``alpha``          float, (V, nu,   Bezier coefficients of the desired actuated-joint outputs
                   M+1)             of each domain: ``B(tau)`` with ``tau = (t - t0_v)/T_v``
                                    (see :mod:`quadhzd.model.bezier`)
``epsilon``        float, ()        output-dynamics gain of ``y'' = -2 eps y' - eps^2 y`` (of the
                                    stabilized controller too, when there is one)
``meta_json``      str, ()          JSON object, one key per part (below)
=================  ===============  ==========================================================

``meta_json`` keys (version 3):

- ``layout``: ``{"q_names": [nq], "actuated": [nu], "feet": [F], "joint_groups": {"hip_roll":
  [...], ...}, "joint_feet": [nu] (optional), "foot_frames": {foot: frame}}``.  Actuated joint
  ``j`` is the column of ``q`` named ``actuated[j]`` (column ``6 + j`` if the names do not
  match); entry ``i`` of each joint group is the joint of foot ``feet[i]`` unless ``joint_feet``
  names each motor's foot; ``foot_frames`` the robot model's frames the contacts were computed at.
- ``cycle``: the hybrid cycle, :meth:`quadhzd.hybrid.GaitCycle.to_dict` --
  ``{"name", "allow_flight", "domains": [{"name", "stance", "motors", "actuated"}], "edges":
  [{"source", "target", "strike", "lift", "relabel", "kind", "feet"}]}`` (domains and edges
  named); domain ``v`` of the cycle is the rows of ``domain == v`` and ``alpha[v]``, its
  ``actuated`` the ``nu`` motors on.  Simulation, analysis and stabilization use it.
- ``mirror``: the left/right relabeling ``{"q_perm": [nq ints], "q_sign": [nq], "u_perm":
  [nu], "u_sign": [nu], "foot_perm": [F]}``: ``q_mirrored = q_sign * q[q_perm]`` (same for
  ``dq``, ``ddq``), ``u_mirrored = u_sign * u[u_perm]``, the mirrored force on foot ``i`` the
  force on foot ``foot_perm[i]`` with ``fy`` negated; an involution.
- ``domains``: per domain ``{"name", "stance", "actuated", "t0", "duration"}`` (the cycle's
  domain, its first row's time and its duration [s]).
- ``step_period`` (``t[-1] - t[0]``, the half cycle) and ``mean_speed`` (achieved [m/s]).
- ``solve``: ``{"speed" (target mean forward speed, m/s), "mu" (friction coefficient),
  "transcription", "effort_limit" (N m: a number, nu numbers or absent), "nodes" (per domain),
  "options", "options_digest", "solver_options", "summary", "solver": {"status", "success",
  "iterations", "wall_time", "cost", "t_setup", "t_function", "t_ipopt", "stages", ...}}``
  (:class:`~quadhzd.io.parts.SolveInfo`; everything but speed, mu, transcription and the
  solver's status and success optional).
- ``controller`` (a stabilized gait): ``{"law": "io" | "vc" | "vc+ff" | "pd", "certificate":
  {...}}``, the law the controller is certified for and the stabilizer's record (status,
  ``stable``, spectral radii, check runs, region estimate, physics check).
- ``provenance``: ``{"created" (ISO 8601 UTC), "quadhzd_version", "build" (versions, Ipopt
  options, ... of the solve), "library" (a library build's record), "interpolated" (a blend's
  sources and weight)}``.
- ``other``: keys of an older file that no part holds, kept as written.
- the JSON is strict (no NaN/Infinity: non-finite numbers are stored as ``null``); key order is
  kept as written.

The stabilized controller's arrays (:class:`~quadhzd.io.parts.StabilizedController`) sit beside
the required ones: ``H0`` (V, nu, nq) and the recorded orbit ``orbit_t`` (N,), ``orbit_q``,
``orbit_dq``, ``orbit_ddq`` (N, nq), ``orbit_domain`` (N,), ``orbit_u`` (N, nu, optional), which
come together; ``Gamma`` (V, nu, 2 nq), ``xi``, ``xi_structure`` (p, 3), ``x_star`` (2 nq),
``law_xi``, ``law_xi_structure``, ``law_x_star`` (2 nq), ``eig_before``, ``eig_after``
(complex), ``bmi_log_json`` (a JSON text), each optional.  Any other array is an *extra*
(numeric, complex, boolean or string, any shape), kept in :attr:`Gait.extra_arrays`.

Every number in the file must be finite and at most 1e9 in magnitude (``t``, ``q``, ``dq``,
``ddq``, ``u``, ``lam``, ``alpha``, the controller's arrays, every numeric extra), ``epsilon``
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

The full cycle is the half cycle followed by its mirror, shifted by ``step_period`` in time
and by the half cycle's forward displacement ``q[-1, 0] - q[0, 0]`` in ``x``
(:meth:`Gait.full_cycle`).

Versions 1 and 2
----------------
Versions 1 and 2 store the same content with ``meta_json`` flat: ``q_names``, ``actuated``,
``feet``, ``joint_groups``, ``joint_feet``, ``foot_frames`` (the layout), ``domains`` (with their
stance, motor masks and ``nodes``), ``edges`` (``{"source", "target": domain indices, "kind":
"impact" | "liftoff", "feet", "relabel"}``), ``relabel`` (the mirror), ``speed``, ``mu``,
``transcription``, ``effort_limit``, ``options``, ``options_digest``, ``solver_options``,
``solver``, ``summary`` (the solve), ``law`` and ``stability`` (the controller),
``created``, ``quadhzd_version``, ``provenance``, ``library``, ``interpolated`` (the
provenance), ``mean_speed``, ``step_period``, and any other key.  Version 2 added ``cycle`` and
``foot_frames`` to version 1; a version-1 file's cycle is the built-in cycle of its ``gait``
name (:func:`quadhzd.hybrid.builtin_cycle`) when it matches its domains, else the cycle its
domains and edges describe, its foot frames those of the built-in robot of its ``robot`` name.
Both are read (:mod:`quadhzd.io.stored`); saving writes version 3.  The flat layout is also
:attr:`Gait.meta`, a read-only view of the parts for code written against it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from ..errors import GaitFileError
from ..model.bezier import bezier, bezier_time, fit_bezier
from .checks import check_finite, check_shape, fail, frozen, json_kind, real_array
from .files import ProtectedInput, atomic_write
from .numbers import NumberError, json_loads, parse_number
from .parts import Layout, Provenance, SolveInfo, StabilizedController, json_mapping, refreeze, same
from .stored import (
    FORMAT_VERSION,
    PART_KEYS,
    REQUIRED_FIELDS,
    REQUIRED_META,
    SCALARS,
    SUPPORTED_VERSIONS,
    archive_fields,
    check_controller,
    check_extra,
    check_grid,
    check_mirror,
    decode,
    extras_view,
    flat_label,
    flat_view,
    flatten_v3,
    v3_label,
)

if TYPE_CHECKING:  # the names of the hints only (CasADi and Pinocchio load with them)
    from ..hybrid import GaitCycle
    from ..model.mirror import Mirror

__all__ = ["Gait", "FORMAT_VERSION", "SUPPORTED_VERSIONS", "REQUIRED_FIELDS", "REQUIRED_META", "MAX_ARRAY_BYTES",
           "MAX_FILE_BYTES", "MAX_EPSILON", "friction_ratio", "contact_summary", "example_gait"]

# Caps on what a gait file may declare, checked on the .npy headers before reading: the largest
# shipped file (vision60_trot_stable.npz) holds 0.44 MB in all, 115 kB in its largest array;
# a trot at the option bound of 100 nodes per domain would hold about 1.5 MB per (K, 18) array.
MAX_ARRAY_BYTES = 64 * 2**20
MAX_FILE_BYTES = 256 * 2**20
# the output gain (far above the shipped gaits' 10-100); the CLI's analyze/stabilize take
# --epsilon up to 1e6
MAX_EPSILON = 1e6


def _fail(src: str, msg: str) -> NoReturn:
    fail(src, msg)


def _declared_sizes(src: str, path: Any) -> None:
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


class ReadOnlyDict(dict[Any, Any]):
    """A dict that refuses to change at the top level (:attr:`Gait.meta`, :attr:`Gait.extras`:
    views of a frozen gait, which a change would not reach).  A copy (``dict(view)``) is a plain
    dict; ``setdefault`` of a key it has returns the value, as a dict's does."""

    def _refuse(self, *args: object, **kwargs: object) -> NoReturn:
        raise TypeError("a view of a frozen Gait's typed parts: build another Gait "
                        "(dataclasses.replace(gait, solve=..., controller=...)) instead of changing it")

    __setitem__ = __delitem__ = pop = popitem = clear = update = __ior__ = _refuse

    def setdefault(self, key: Any, default: Any = None) -> Any:
        if key in self:
            return self[key]
        self._refuse()

    def __reduce__(self) -> tuple[type, tuple[dict[Any, Any]]]:  # copies and pickles are plain dicts
        return (dict, (dict(self),))

    def __copy__(self) -> dict[Any, Any]:
        return dict(self)


def _core_arrays(src: str, t: ArrayLike, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike, u: ArrayLike,
                 domain: ArrayLike, lam: ArrayLike, alpha: ArrayLike, nq: int | None = None, nu: int | None = None,
                 n_feet: int | None = None, n_dom: int | None = None, why: Mapping[str, str] | None = None
                 ) -> dict[str, np.ndarray]:
    """The gait's arrays, checked (dtype, shape, finite) and read-only; the sizes not given are
    the arrays' own (``q``'s columns, ``u``'s, ``lam``'s feet, ``alpha``'s domains).  ``why``
    says where a size given comes from (``"nq"``, ``"nu"``, ``"feet"`` -> a text for the message)."""
    why = why or {}
    from ..hybrid.cycle import MAX_DOMAINS  # loads Pinocchio, CasADi: import quadhzd.io stays cheap

    out: dict[str, np.ndarray] = {}
    tt = real_array(src, "t", t).astype(float)
    if tt.ndim != 1 or tt.size < 2:
        _fail(src, f"field 't' has shape {tt.shape}, expected (K,) with K >= 2")
    k = tt.size
    check_finite(src, "t", tt)
    if np.any(np.diff(tt) < 0):
        i = int(np.flatnonzero(np.diff(tt) < 0)[0])
        _fail(src, f"field 't' must be finite and non-decreasing (t[{i}] > t[{i + 1}])")
    out["t"] = tt
    for name, val, least in (("q", q, 7), ("dq", dq, 7), ("ddq", ddq, 7), ("u", u, 1)):
        arr = real_array(src, name, val).astype(float)
        size = nu if name == "u" else nq
        if size is None:  # the first of q and u gives the size
            if arr.ndim != 2 or arr.shape[0] != k or arr.shape[1] < least:
                _fail(src, f"field '{name}' has shape {arr.shape}, expected (K={k}, "
                           f"{'nu' if name == 'u' else 'nq'} >= {least})")
            size = arr.shape[1]
            nq, nu = (nq, size) if name == "u" else (size, nu)
        check_shape(src, name, arr, (k, size), f"(K={k}, {size}){why.get('nu' if name == 'u' else 'nq', '')}")
        check_finite(src, name, arr)
        out[name] = arr
    dom = real_array(src, "domain", domain, "biu")
    check_shape(src, "domain", dom, (k,), f"(K={k},)")
    out["domain"] = dom.astype(np.int64)
    lm = real_array(src, "lam", lam).astype(float)
    if lm.ndim != 2 or lm.shape[0] != k or lm.shape[1] % 3 or lm.shape[1] == 0 or (
            n_feet is not None and lm.shape[1] != 3 * n_feet):
        _fail(src, f"field 'lam' has shape {lm.shape}, expected (K={k}, "
                   f"{'3*feet' if n_feet is None else 3 * n_feet}){why.get('feet', '')}")
    check_finite(src, "lam", lm)
    out["lam"] = lm
    al = real_array(src, "alpha", alpha).astype(float)
    if al.ndim != 3 or al.shape[0] < 1 or al.shape[1] != nu or al.shape[2] < 1 or (
            n_dom is not None and al.shape[0] != n_dom):
        _fail(src, f"field 'alpha' has shape {al.shape}, expected ({'V' if n_dom is None else n_dom}, {nu}, M+1)"
                   f"{why.get('nu', '')}")
    if al.shape[0] > MAX_DOMAINS:
        _fail(src, f"field 'alpha' has V={al.shape[0]} domains; a cycle has at most {MAX_DOMAINS}")
    check_finite(src, "alpha", al)
    out["alpha"] = al
    n = al.shape[0]
    if out["domain"].min() < 0 or out["domain"].max() >= n:
        _fail(src, f"field 'domain' has indices outside 0..{n - 1}")
    return {name: frozen(arr) for name, arr in out.items()}


_LAYOUT_WHY = {"nq": " (layout.q_names)", "nu": " (layout.actuated)", "feet": " (layout.feet)"}


def _named_sizes(meta: object, label: Callable[[str], str]) -> dict[str, Any]:
    """The sizes a flat meta's names give (``nq`` of ``q_names``, ``nu`` of ``actuated``, the
    feet), with where each comes from; a size whose names are no list of strings is left to
    the arrays (and the names' check names them)."""
    out: dict[str, Any] = {"why": {}}
    if not isinstance(meta, Mapping):
        return out
    for key, size, what, unit in (("q_names", "nq", "nq", "columns"), ("actuated", "nu", "nu", "motors"),
                                  ("feet", "n_feet", "feet", "feet")):
        names = meta.get(key)
        if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
            out[size] = len(names)
            out["why"][what] = f" (meta '{label(key)}' names {len(names)} {unit})"
    return out


def _epsilon(src: str, epsilon: ArrayLike) -> float:
    eps = real_array(src, "epsilon", epsilon)
    if eps.shape != ():
        _fail(src, f"field 'epsilon' has shape {eps.shape}, expected a scalar")
    try:
        return float(parse_number(eps.item(), 0.0, MAX_EPSILON, above=True))
    except NumberError as exc:
        _fail(src, f"field 'epsilon' is {exc.got}, expected {exc.expected}")


_PARTS = ("durations", "layout", "cycle", "mirror", "solve", "controller", "provenance", "other", "extra_arrays")


@dataclasses.dataclass(frozen=True, eq=False, init=False, repr=False)
class Gait:
    """One designed half cycle of a periodic HZD gait, frozen (see the module docstring for
    the parts and the file format).

    Build it from the arrays and the typed parts (``layout``, ``cycle``, ``mirror`` and
    ``solve`` required; ``durations`` default to the time spans of the domains' rows,
    ``provenance`` to now and this quadhzd), or, as versions 1 and 2 stored it, from the arrays,
    a flat ``meta`` dict and ``extras`` (``step_period``, ``mean_speed``, ``created`` and
    ``quadhzd_version`` filled in when missing).  Either way everything is validated as on
    :meth:`load`, raising :class:`~quadhzd.errors.GaitFileError` in one line naming the field.
    Equal gaits (``==``) have equal arrays and parts; where a gait came from (``source``,
    ``format_version``, ``source_sha256``) is not compared.
    """

    robot: str  # the robot's name, e.g. "vision60"
    gait: str  # the gait's name, e.g. "trot"
    urdf_sha256: str  # sha256 of the URDF the gait was designed on ("" if unknown)
    # the half cycle's K rows (checked, read-only)
    t: np.ndarray  # (K,) time [s], non-decreasing
    q: np.ndarray  # (K, nq) configuration
    dq: np.ndarray  # (K, nq)
    ddq: np.ndarray  # (K, nq)
    u: np.ndarray  # (K, nu) motor torques [N m]
    domain: np.ndarray  # (K,) domain index of each row
    lam: np.ndarray  # (K, 3 x feet) contact forces [N]
    alpha: np.ndarray  # (V, nu, M+1) Bezier coefficients of the outputs per domain
    epsilon: float  # the IO laws' output gain
    durations: tuple[float, ...]  # (V,) of the domains [s]
    layout: Layout  # the robot's coordinates by name: nq, nu, the feet
    cycle: GaitCycle  # the hybrid cycle: domains (stance, motors) and edges
    mirror: Mirror  # the left/right relabeling
    solve: SolveInfo  # the problem solved and how the solve went
    controller: StabilizedController | None  # what a stabilizer wrote, or None
    provenance: Provenance  # when and by what
    other: Mapping[str, Any]  # keys of an older file no part holds (plain JSON), kept
    extra_arrays: Mapping[str, np.ndarray]  # any other array of the file, kept
    # where it came from (not compared; set by load, not by dataclasses.replace)
    source: str = dataclasses.field(init=False, compare=False)  # the file read, or "<Gait>"
    format_version: int = dataclasses.field(init=False, compare=False)  # of the file read
    source_sha256: str | None = dataclasses.field(init=False, compare=False)  # of the bytes read

    def __init__(self, *, robot: str, gait: str, t: ArrayLike, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike,
                 u: ArrayLike, domain: ArrayLike, lam: ArrayLike, alpha: ArrayLike, epsilon: ArrayLike,
                 urdf_sha256: str = "", durations: tuple[float, ...] | None = None, layout: Layout | None = None,
                 cycle: GaitCycle | None = None, mirror: Mirror | None = None, solve: SolveInfo | None = None,
                 controller: StabilizedController | None = None, provenance: Provenance | None = None,
                 other: Mapping[str, Any] | None = None, extra_arrays: Mapping[str, ArrayLike] | None = None,
                 meta: Mapping[str, Any] | None = None, extras: Mapping[str, ArrayLike] | None = None,
                 _source: str = "<Gait>", _version: int = FORMAT_VERSION, _sha256: str | None = None,
                 _v3: bool = False) -> None:
        src = str(_source)
        put = object.__setattr__
        put(self, "source", src)
        put(self, "format_version", int(_version))
        put(self, "source_sha256", _sha256)
        for name, value in (("robot", robot), ("gait", gait), ("urdf_sha256", urdf_sha256)):
            if not isinstance(value, str):
                _fail(src, f"field '{name}' must be a string, got {type(value).__name__}")
            put(self, name, value)
        stored = meta is not None or extras is not None
        given = {"durations": durations, "layout": layout, "cycle": cycle, "mirror": mirror, "solve": solve,
                 "controller": controller, "provenance": provenance, "other": other, "extra_arrays": extra_arrays}
        if stored:
            typed = [n for n, v in given.items() if v is not None]
            if typed:
                raise TypeError(f"Gait: give the typed parts or meta= and extras= (the stored form of versions 1 "
                                f"and 2), not both ('{typed[0]}' and meta)")
            arrays = _core_arrays(src, t, q, dq, ddq, u, domain, lam, alpha,
                                  **_named_sizes(meta, v3_label if _v3 else flat_label))
            parts = decode(src, meta if meta is not None else {}, dict(extras or {}), robot=robot, gait_name=gait,
                           label=v3_label if _v3 else flat_label, **{k: arrays[k] for k in
                                                                      ("t", "q", "u", "domain", "lam", "alpha")})
        else:
            missing = [n for n in ("layout", "cycle", "mirror", "solve") if given[n] is None]
            if missing:
                raise TypeError(f"Gait: missing the typed part '{missing[0]}' (or give meta=, the stored form)")
            from ..hybrid import GaitCycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap

            for name, kind in (("layout", Layout), ("cycle", GaitCycle)):  # the sizes of the arrays
                if not isinstance(given[name], kind):
                    _fail(src, f"field '{name}' must be a {kind.__name__}, got {type(given[name]).__name__}")
            assert layout is not None and cycle is not None
            arrays = _core_arrays(src, t, q, dq, ddq, u, domain, lam, alpha, layout.nq, layout.nu,
                                  layout.n_feet, len(cycle.domains), _LAYOUT_WHY)
            parts = dict(given)
            if durations is None:
                starts = np.concatenate(([0], np.flatnonzero(np.diff(arrays["domain"]) != 0) + 1, [len(arrays["t"])]))
                parts["durations"] = tuple(float(arrays["t"][b - 1] - arrays["t"][a])
                                           for a, b in zip(starts[:-1], starts[1:]))
            if provenance is None:
                parts["provenance"] = Provenance()
            parts["other"] = {} if other is None else other
            parts["extra_arrays"] = {} if extra_arrays is None else extra_arrays
        for name, arr in arrays.items():
            put(self, name, arr)
        put(self, "epsilon", _epsilon(src, epsilon))
        for name in _PARTS:
            put(self, name, parts[name])
        self._check()

    def _check(self) -> None:
        """The typed parts agree with each other and with the arrays (checked against the
        layout's and the cycle's sizes before: :func:`_core_arrays`); the one-line errors name the
        field."""
        from ..hybrid import GaitCycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap
        from ..model.mirror import Mirror  # loads CasADi: import quadhzd.io stays cheap

        src = self.source
        for name, kind in (("layout", Layout), ("cycle", GaitCycle), ("mirror", Mirror), ("solve", SolveInfo),
                           ("provenance", Provenance)):
            if not isinstance(getattr(self, name), kind):
                _fail(src, f"field '{name}' must be a {kind.__name__}, got {type(getattr(self, name)).__name__}")
        if self.controller is not None and not isinstance(self.controller, StabilizedController):
            _fail(src, f"field 'controller' must be a StabilizedController or None, got "
                       f"{type(self.controller).__name__}")
        lay, cyc = self.layout, self.cycle
        nq, nu, nf, nv = lay.nq, lay.nu, lay.n_feet, len(cyc.domains)
        try:
            durations = tuple(float(parse_number(d, 0.0, above=True)) for d in self.durations)
        except (NumberError, TypeError) as exc:
            _fail(src, f"field 'durations' must be {nv} numbers > 0 ({exc})")
        if len(durations) != nv:
            _fail(src, f"field 'durations' has {len(durations)} entries, expected {nv} (one per domain of the cycle)")
        object.__setattr__(self, "durations", durations)
        check_grid(src, self.t, self.domain, list(durations), None, None, lambda v: f"field 'durations[{v}]'")
        for d in cyc.domains:
            if d.motor_mask().size != nu:
                _fail(src, f"field 'cycle': domain {d.name} has a mask of {d.motor_mask().size} motors, the "
                           f"gait {nu} ('layout.actuated')")
            if not set(d.stance) <= set(lay.feet):
                _fail(src, f"field 'cycle': domain {d.name} stands on {list(d.stance)}, not all of them "
                           f"feet of 'layout.feet' {list(lay.feet)}")
        check_mirror(src, "field 'mirror'", self.mirror.as_dict(), nq, nu, nf)
        lim = self.solve.effort_limit
        if isinstance(lim, tuple) and len(lim) != nu:
            _fail(src, f"field 'solve.effort_limit' has {len(lim)} limits, expected one number or {nu}")
        if self.solve.nodes is not None and len(self.solve.nodes) != nv:
            _fail(src, f"field 'solve.nodes' has {len(self.solve.nodes)} entries, expected {nv} (one per domain)")
        if self.controller is not None:
            check_controller(src, self.controller, nv, nu, nq)
        other = json_mapping(src, "other", self.other)
        clash = sorted(set(other) & set(PART_KEYS))
        if clash:
            _fail(src, f"field 'other' holds '{clash[0]}', a key of the typed parts")
        object.__setattr__(self, "other", other)
        if not isinstance(self.extra_arrays, Mapping):
            _fail(src, "field 'extra_arrays' must map names to arrays")
        object.__setattr__(self, "extra_arrays", {name: check_extra(src, name, arr)
                                                  for name, arr in self.extra_arrays.items()})

    # ------------------------------------------------------------------ file I/O
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the gait to ``path`` (format version 3) atomically (temporary file in the same
        folder, then ``os.replace``); returns the path.  On any error the previous file is left
        intact."""
        path = Path(path)
        fields = archive_fields(self)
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
    def load(cls, path: str | os.PathLike[str]) -> Gait:
        """Read and validate a gait file (format 1, 2 or 3); raise a one-line GaitFileError on
        any problem."""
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
                       f"{', '.join(map(str, SUPPORTED_VERSIONS[:-1]))} and {SUPPORTED_VERSIONS[-1]})")
        for name in REQUIRED_FIELDS:
            if name not in data:
                _fail(src, f"field '{name}' is missing")
        for name, kind in SCALARS.items():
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
        v3 = int(ver) >= 3
        if v3:
            if not isinstance(meta, Mapping):
                _fail(src, f"field 'meta_json' is a JSON {json_kind(meta)}, expected a JSON object")
            meta = flatten_v3(src, meta)
        extras = {n: a for n, a in data.items() if n not in REQUIRED_FIELDS}
        return cls(robot=str(data["robot"]), gait=str(data["gait"]), urdf_sha256=str(data["urdf_sha256"]),
                   t=data["t"], q=data["q"], dq=data["dq"], ddq=data["ddq"], u=data["u"], domain=data["domain"],
                   lam=data["lam"], alpha=data["alpha"], epsilon=data["epsilon"], meta=meta, extras=extras,
                   _source=src, _version=int(ver), _sha256=hashlib.sha256(raw).hexdigest(), _v3=v3)

    # ------------------------------------------------------------------ views of the parts
    @property
    def meta(self) -> dict[str, Any]:
        """The parts in the flat layout of format versions 1 and 2 (``meta["domains"]``,
        ``meta["solver"]``, ``meta["stability"]``, ...), read-only: a view for code written
        against it (read :attr:`solve`, :attr:`controller`, ... instead).  Its ``"stability"``
        is the controller's certificate itself."""
        return ReadOnlyDict(flat_view(self))

    @property
    def extras(self) -> dict[str, np.ndarray]:
        """Every array of the file besides the required ones, by name (the controller's
        ``H0``, ``orbit_t``, ..., ``x_star`` and :attr:`extra_arrays`), read-only."""
        return ReadOnlyDict(extras_view(self))

    # ------------------------------------------------------------------ convenience
    @property
    def foot_frames(self) -> dict[str, str] | None:
        """Foot -> frame name of the robot model the gait was designed on, or None."""
        ff = self.layout.foot_frames
        return None if ff is None else dict(ff)

    @property
    def feet(self) -> list[str]:
        return list(self.layout.feet)

    @property
    def step_period(self) -> float:
        """The half cycle's duration ``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @property
    def mean_speed(self) -> float:
        """The achieved mean forward speed over the half cycle [m/s]."""
        span = self.step_period
        return float(self.q[-1, 0] - self.q[0, 0]) / span if span > 0 else 0.0

    @property
    def success(self) -> bool:
        return self.solve.success

    @property
    def law(self) -> str | None:
        """The feedback law this gait's controller is certified for (``"io"``, ``"vc"``,
        ``"vc+ff"``, ``"pd"``): the controller's ``law`` when its certificate is not marked
        unstable, or ``"io"`` for a stabilized file that predates the field (the stabilizer
        certified the IO law only); None for a gait that certifies nothing."""
        c = self.controller
        if c is None or not isinstance(c.certificate, Mapping) or c.certificate.get("stable") is False:
            return None  # e.g. a --save-failed file: not converged, or worse in physics
        if c.law is not None:
            return c.law
        return "io" if c.H0 is not None else None

    def stance(self) -> np.ndarray:
        """(K, F) bool: which feet stand in each row (from the row's domain)."""
        table = np.array([[f in d.stance for f in self.layout.feet] for d in self.cycle.domains])
        return table[self.domain]

    def actuated_q_columns(self) -> list[int]:
        """Column of ``q`` holding each actuated joint (by name, else ``6 + j``)."""
        return self.layout.actuated_q_columns()

    def mirror_q(self, q: ArrayLike) -> np.ndarray:
        """Left/right mirror of configurations (or velocities) ``q`` (..., nq)."""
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

        Returns (nu,) for a scalar time or (n, nu) for an array; with ``derivatives=True`` the
        tuple (B, dB/dt, d2B/dt2).
        """
        v = int(domain_index)
        if not 0 <= v < self.alpha.shape[0]:
            raise IndexError(f"domain_index {v} outside 0..{self.alpha.shape[0] - 1}")
        t_local = np.asarray(t_local, dtype=float)
        tt = t_local[..., None] if t_local.ndim else t_local
        duration = self.durations[v]
        if derivatives:
            return bezier_time(self.alpha[v], tt, duration)
        return bezier(self.alpha[v], tt / duration)

    def summary(self) -> str:
        """Readable multi-line summary (``quadhzd info FILE``)."""
        sol, prov = self.solve, self.provenance
        lines = [f"gait {self.gait!r} on robot {self.robot!r} (urdf sha256 "
                 f"{self.urdf_sha256[:12] or '-'}), format {self.format_version}, "
                 f"quadhzd {prov.quadhzd_version}, created {prov.created}"]
        lines.append(f"half cycle: {len(self.cycle.domains)} domains, step period "
                     f"{self.step_period:.4g} s, {self.t.size} rows, Bezier degree "
                     f"{self.alpha.shape[2] - 1}, epsilon {self.epsilon:g}, cycle {self.cycle.name!r}, "
                     f"nq {self.layout.nq}, nu {self.layout.nu}")
        starts = np.concatenate(([0], np.flatnonzero(np.diff(self.domain) != 0) + 1))
        for v, d in enumerate(self.cycle.domains):
            lines.append(f"  D{v} {d.name:<12} stance {'+'.join(d.stance) or 'none':<12} "
                         f"t0 {self.t[starts[v]]:.4g} s  duration {self.durations[v]:.4g} s")
        for e in self.cycle.edges:
            kind = "impact" if e.strike else "liftoff"
            lines.append(f"  edge D{self.cycle.index(e.source)} -> D{self.cycle.index(e.target)}: {kind} "
                         f"{'+'.join(e.strike + e.lift)}{' (relabel)' if e.relabel else ''}")
        lines.append(f"speed: target {sol.speed:.4g} m/s, mean {self.mean_speed:.4g} m/s; "
                     f"mu {sol.mu:g}; transcription {sol.transcription}")

        def fmt(value: object, f: str) -> str:
            return f"{value:{f}}" if isinstance(value, (int, float)) else str(value)
        lines.append(f"solver: status {sol.status}, success {sol.success}, "
                     f"iterations {fmt(sol.iterations, 'd')}, wall time {fmt(sol.wall_time, '.3g')} s,"
                     f" cost {fmt(sol.cost, '.6g')}")
        groups = self.layout.joint_groups
        if groups:
            parts = [f"{g.replace('_', ' ')} {np.abs(self.u[:, list(idx)]).max():.3g}"
                     for g, idx in groups.items() if idx]
            lines.append("max |u| [N m]: " + ", ".join(parts))
        fn, ratio = self.normal_force_and_friction_ratio()
        if np.any(np.isfinite(fn)):
            lines.append(f"contact: min normal force {np.nanmin(fn):.4g} N, max |f_t|/f_n "
                         f"{np.nanmax(ratio):.3g} (mu {sol.mu:g})")
        else:
            lines.append("contact: no stance rows")
        c = self.controller
        if c is not None:
            st = c.certificate or {}
            lines.append(f"controller: law {c.law or ('io' if c.H0 is not None else '-')}, "
                         f"{'stabilized (H0 on a recorded orbit)' if c.H0 is not None else 'the Bezier outputs'}"
                         f", certificate {st.get('status', 'none')}"
                         + ("" if c.stable is None else f", stable {c.stable}"))
            lines += _certificate_lines(st)
        extras = self.extras
        if extras:
            desc = [f"{n} {a.dtype}{list(a.shape)}" for n, a in sorted(extras.items())]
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

    def __eq__(self, other: object) -> bool:
        return same(self, other)

    __hash__ = None  # type: ignore[assignment]

    def __setstate__(self, state: dict[str, Any]) -> None:  # unpickled (e.g. in a worker): read-only again
        refreeze(state)
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return (f"Gait({self.gait!r}, robot={self.robot!r}, K={self.t.size}, "
                f"V={self.alpha.shape[0]}, step_period={self.step_period:.4g}"
                + (f", controller={self.controller.law or 'io'!r}" if self.controller is not None else "") + ")")


UNLOADED = 1e-6  # a stance force below this fraction of the largest one is a foot lifting off


def _certificate_lines(st: Mapping[str, Any]) -> list[str]:
    """What ``quadhzd info`` says of a controller's certificate: its rate before and after,
    the pieces at a corner, the BMI's feedback shrunk to the least that keeps the rate, the l2
    gain bound of a robust design and the physics check (each
    only when the certificate holds it)."""
    def num(key: str, where: Mapping[str, Any] = st) -> str | None:
        v = where.get(key)
        return f"{v:.4g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    out = []
    before, after = num("rho_before"), num("rho_after")
    if after is not None:
        pieces = st.get("pieces") or []
        its = st.get("iterations")
        out.append(f"  rate {before or '-'} -> {after}"
                   + (f" over {len(pieces) + 1} pieces at its corners" if pieces else "")
                   + (f", {its} BMI iteration(s)" if isinstance(its, int) else ""))
    least = st.get("least")
    if isinstance(least, Mapping) and num("norm_after", least) is not None:
        out.append(f"  feedback |xi| {num('norm_before', least) or '-'} -> "
                   f"{num('norm_after', least)}: the smallest that keeps the rate below "
                   f"{num('target', least) or '-'}")
    choice = st.get("choice")
    if isinstance(choice, Mapping) and isinstance(choice.get("candidates"), list):
        cands = [c for c in choice["candidates"] if isinstance(c, Mapping)]
        k = choice.get("chosen")
        if cands and isinstance(k, int) and 0 <= k < len(cands):
            scores = ", ".join(f"|xi| {num('norm', c)}: {c.get('score')}" for c in cands)
            out.append(f"  written: |xi| {num('norm', cands[k])}, of the certified candidates "
                       f"the one that survives most in MuJoCo (scenarios survived: {scores})")
    rob = st.get("robust")
    if isinstance(rob, Mapping) and num("gain_after", rob) is not None:
        out.append(f"  l2 gain bound from {', '.join(map(str, rob.get('inputs') or []))} at rate "
                   f"{num('rate', rob)}: {num('gain_before', rob) or '-'} -> "
                   f"{num('gain_after', rob)}")
    phys = st.get("physics")
    if isinstance(phys, Mapping) and isinstance(phys.get("after"), Mapping):
        b, a = phys.get("before") or {}, phys["after"]
        verdict = "worse than its input" if phys.get("worse") else "not worse than its input"
        dt = phys.get("physics_timestep")  # a check stored before 2026-12-22 has none
        step = (f"{1e3 * dt:.3g} ms steps" if isinstance(dt, (int, float)) and dt > 0
                else "physics step not recorded")
        if phys.get("mode") == "quick":
            out.append(f"  MuJoCo ({phys.get('law')}, {num('seconds', phys)} s, {step}): survived "
                       f"{sum(bool(v) for v in a.values())} of {len(a)} quick scenarios, input "
                       f"{sum(bool(v) for v in b.values())} of {len(b)}: {verdict}")
        else:
            out.append(f"  MuJoCo ({phys.get('law')}, {step}) margins: {verdict}")
    return out


def friction_ratio(lam: ArrayLike, stance: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(K, F) normal force f_n (NaN where the foot swings) and |f_t| / f_n, NaN where the foot
    swings or is unloading: at a designed lift-off both force components vanish and their ratio
    (e.g. 1e-10 N over 1e-33 N) says nothing about friction, so it is left out below
    :data:`UNLOADED` times the largest normal force of the run."""
    lam = np.asarray(lam, float)
    f = lam.reshape(len(lam), -1, 3)
    stance = np.asarray(stance, bool)
    fn = np.where(stance, f[:, :, 2], np.nan)
    floor = UNLOADED * (np.nanmax(fn) if np.any(stance) else 0.0)
    ft = np.hypot(f[:, :, 0], f[:, :, 1])
    loaded = stance & (f[:, :, 2] > max(floor, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(loaded, ft / f[:, :, 2], np.nan)
    return fn, ratio


def contact_summary(lam: ArrayLike, stance: ArrayLike) -> tuple[float, float]:
    """(min normal force over the stance samples, max friction ratio over the loaded ones): the
    ``meta["summary"]`` entries of a gait (0 and 0 without stance samples)."""
    fn, ratio = friction_ratio(lam, stance)
    has = np.isfinite(fn)
    return (float(np.nanmin(fn)) if has.any() else 0.0,
            float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 0.0)


def example_gait(n_per_domain: int = 11, speed: float = 0.5, step_period: float = 0.3,
                 degree: int = 5) -> Gait:
    """A small synthetic 2-domain trot (sinusoidal joints) with every field of the format.

    It is *not* a dynamically consistent gait: it exists so tests, examples and plots can run
    without a solver.  Domain 0 stands on FL+RR; the FR+RL impact starts domain 1 (all four
    feet); the FL+RR lift-off with relabeling closes the half cycle.
    """
    feet = ["FL", "FR", "RL", "RR"]
    nu = 12  # the built-in robots' motors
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
    u = np.stack([(8.0 if j % 3 == 0 else 25.0) * np.sin(w * t + j) for j in range(nu)], axis=1)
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
    from ..hybrid import Domain, Edge, GaitCycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap
    from ..model.mirror import Mirror  # loads CasADi: import quadhzd.io stays cheap

    cycle = GaitCycle("example", (Domain("diag", ("FL", "RR"), (True,) * nu),
                                  Domain("quad", tuple(feet), tuple(
                                      not (g == "hip_pitch" and f in ("RL", "RR"))
                                      for f in feet for g in groups))),
                      (Edge("diag", "quad", strike=("FR", "RL")),
                       Edge("quad", "diag", lift=("FL", "RR"), relabel=True)))
    swap = [1, 0, 3, 2]
    q_perm = list(range(6)) + [6 + 3 * swap[i // 3] + i % 3 for i in range(nu)]
    u_perm = [3 * swap[i // 3] + i % 3 for i in range(nu)]
    u_sign = [-1.0 if i % 3 == 0 else 1.0 for i in range(nu)]
    mirror = Mirror(np.array(q_perm), np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0] + u_sign), np.array(u_perm),
                    np.array(u_sign), np.array(swap))
    layout = Layout(("base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll") + tuple(actuated),
                    tuple(actuated), tuple(feet), {g: tuple(3 * i + n for i in range(4)) for n, g in enumerate(groups)},
                    foot_frames={f: f"{f}_foot" for f in feet})
    solve = SolveInfo(status="synthetic", success=True, speed=speed, mu=0.6, transcription="synthetic",
                      iterations=0, wall_time=0.0, cost=float(np.sum(u**2)))
    return Gait(robot="vision60", gait="trot", urdf_sha256="0" * 64, t=t, q=q, dq=dq, ddq=ddq,
                u=u, domain=domain, lam=lam, alpha=alpha, epsilon=10.0, durations=(half, half), layout=layout,
                cycle=cycle, mirror=mirror, solve=solve)
