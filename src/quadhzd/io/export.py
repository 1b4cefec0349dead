"""Export a gait file for an embedded controller (``quadhzd export``): JSON, CSV or a C header.

:func:`export_gait` reads a gait file (:meth:`quadhzd.io.gaitfile.Gait.load`) and writes what a
controller on the robot needs to run it, nothing the controller cannot use (no samples of the
optimizer's trajectory, no solver log).  :func:`controller_doc` builds the document (a dict,
the JSON object below); :func:`render` writes it in one of :data:`FORMATS`.

JSON, ``format_version`` 1
--------------------------
One object.  ``V`` is the number of domains of the half cycle, ``M`` the Bezier degree, ``F``
the number of feet, ``J = 12`` the joints (motors), ``n = 18`` the coordinates of ``q``.
Joint ``j`` (of ``joints``) is column ``joint_q_columns[j]`` of ``q``.

=====================  ======================================================================
key                    meaning
=====================  ======================================================================
``format``             ``"quadhzd-controller"``
``format_version``     ``1`` (an incompatible change raises it)
``source``             ``{"file", "sha256", "robot", "urdf_sha256", "gait",
                       "gait_format_version", "created", "exported_by"}``: the gait file
                       (its name and sha256) and what it was designed on
``robot``              ``{"name", "urdf_sha256", "effort_limit": [J]}`` of the robot model the
                       PD gains were computed on (N m)
``q_names``            ``n`` names: x, y, z [m], yaw, pitch, roll [rad] (``R = Rz Ry Rx``), the
                       12 joints [rad]; the column order of ``H0`` and the orbit
``joints``             ``J`` joint (motor) names: the rows of ``alpha``, ``active``, ``H0``
``joint_q_columns``    ``J`` ints: column of ``q`` of each joint
``feet``               ``F`` foot names
``half_period``        duration of the half cycle [s] (sum of the durations)
``speed``              target and ``mean_speed`` achieved forward speed [m/s]
``bezier``             ``{"degree": M, "tau", "basis"}``: the desired position of joint ``j`` in
                       domain ``v`` is ``b_j(s) = sum_k alpha[j][k] C(M,k) tau^k (1-tau)^(M-k)``
                       with ``tau = s / T_v``, ``s = t - t0_v`` the time since the domain
                       began; ``db/dt = (1/T_v) db/dtau``.  ``tau`` is 0..1 over the designed
                       duration (the simulator's controllers evaluate the polynomial past 1
                       when a domain lasts longer)
``domains``            ``V`` objects ``{"index", "name", "t0", "duration", "stance": [feet],
                       "active": [J bools], "alpha": [J][M+1]}``: domain start ``t0_v`` in
                       the half cycle [s], designed duration ``T_v`` [s], stance feet, which
                       motors act (an inactive motor gets zero torque: its ``alpha`` row is
                       not a constraint), the Bezier coefficients
``edges``              ``{"source", "target", "kind", "feet", "relabel"}``: domain indices;
                       ``kind`` ``"impact"`` (``feet`` strike) or ``"liftoff"`` (``feet``
                       lift: their normal force reaches 0, or the designed duration ends);
                       ``relabel`` true on the edge that closes the half cycle
``mirror``             the second half cycle (below): ``q_perm``, ``q_sign`` (``n``),
                       ``u_perm``, ``u_sign`` (``J``), ``foot_perm`` (``F``), and readable
                       ``joints: [{"joint", "from", "sign"}]``, ``feet: [{"foot", "from"}]``
``epsilon``            IO output-dynamics gain: ``ydd = -2 eps yd - eps^2 y`` (the stabilized
                       controller's when stabilized)
``controller``         ``"stabilized"`` (the file stores ``H0`` and its orbit) or ``"nominal"``
``pd``                 ``{"kp", "kd", "rule"}``: the one PD gain rule of
                       :func:`quadhzd.sim.control.default_gains`, the same for every joint:
                       ``u_j = -kp (q_j - b_j) - kd (dq_j - db_j/dt)`` on active motors, 0 on
                       the others, clipped to ``robot.effort_limit``
``stabilized``         ``null``, or ``{"H0": [V][J][n], "Gamma": null | [V][J][2n],
                       "orbit": [V objects {"domain", "s": [N_v], "q": [N_v][n],
                       "dq": [N_v][n], "ddq": [N_v][n]}], "outputs", "interpolation"}``
=====================  ======================================================================

**Second half cycle.**  Start in half ``h = 0`` in domain 0; on every edge with ``relabel``
true, ``h`` flips.  In half 1 the robot runs the mirrored gait: domain ``v`` stands on foot
``feet[i]`` iff ``feet[foot_perm[i]]`` is in its ``stance``; motor ``j`` acts iff
``active[u_perm[j]]``; the desired position is ``b_j = u_sign[j] * b_{u_perm[j]}`` (same
``tau``); a state maps as ``(P q)_c = q_sign[c] * q[q_perm[c]]`` (velocities alike).  The
mirror is an involution.

**Stabilized controller** (``controller == "stabilized"``, a file of ``quadhzd stabilize``).
The outputs of domain ``v`` are ``y = H0_v (q - q*_v(s))`` (rows of inactive motors are zero;
the IO law uses the active rows), driven by ``ydd = -2 eps yd - eps^2 y`` (plus
``Gamma_v (x - x*_v(s))``, ``x = (q, dq)``, when ``Gamma`` is given).  ``q*_v(s)`` is the
recorded closed-loop orbit of domain ``v``, sampled at local times ``s`` (from 0 at the
domain's start; its last ``s`` is the orbit's duration of the domain, which may differ from
``T_v``): ``q*`` is the cubic Hermite interpolant of ``q`` with slopes ``dq``, ``dq*`` the cubic
Hermite interpolant of ``dq`` with slopes ``ddq``, ``ddq*`` the not-a-knot cubic spline of
``ddq``, each extrapolated past the last sample (as :class:`quadhzd.sim.runs.StoredOrbit`).
So the desired outputs are ``H0_v q*``, ``H0_v dq*``, ``H0_v ddq*``.  In half 1,
``y = H0_v (P q - q*_v(s))`` and the torques are mapped back, ``u_j = u_sign[j] u_rel[u_perm[j]]``.
A PD law on these outputs (``playback --controller vc``) is ``u_rel = -kp y - kd dy``.

CSV
---
One long table, header ``field,domain,name,i,k,value``, one row per number; cells that do not
apply are empty.  ``domain`` is a domain index, ``name`` the joint, foot or coordinate the
row is about, ``i``, ``k`` indices:

- scalars (``domain``, ``name``, ``i``, ``k`` empty): ``format``, ``format_version``,
  ``robot``, ``gait``, ``source_file``, ``source_sha256``, ``urdf_sha256``, ``controller``,
  ``degree``, ``epsilon``, ``kp``, ``kd``, ``half_period``, ``n_domains``;
- ``q_name`` (``i``, ``name``), ``joint`` (``i`` = j, ``name``, ``value`` its ``q`` column),
  ``foot`` (``i``, ``name``), ``effort_limit`` (``i`` = j, ``name`` joint);
- per domain: ``domain_name`` (``name``), ``t0``, ``duration``, ``stance`` (``name`` foot,
  ``i`` its index, value 0/1), ``active`` (``name`` joint, ``i`` = j, 0/1), ``alpha``
  (``name`` joint, ``i`` = j, ``k`` the coefficient index; one row per (domain, joint,
  coefficient));
- ``edge`` (``domain`` its source, ``name`` its kind, ``i`` the edge index, ``k`` the target,
  value relabel 0/1) and ``edge_foot`` (``domain`` the source, ``name`` a foot, ``i`` the edge
  index, value 1);
- the mirror: ``mirror_q_perm``, ``mirror_q_sign`` (``i`` = c, ``name`` ``q_names[c]``),
  ``mirror_u_perm``, ``mirror_u_sign`` (``i`` = j), ``mirror_foot_perm`` (``i``);
- stabilized only: ``H0`` (``domain``, ``name`` joint, ``i`` = j, ``k`` = q column), ``Gamma``
  (``k`` = state column 0..2n-1), ``orbit_s`` (``domain``, ``i`` = sample), ``orbit_q``,
  ``orbit_dq``, ``orbit_ddq`` (``domain``, ``name`` the coordinate, ``i`` = sample, ``k`` = q
  column).

C header
--------
``#define QHZD_FORMAT_VERSION``, ``QHZD_N_DOMAINS``, ``QHZD_N_JOINTS``, ``QHZD_NQ``,
``QHZD_N_FEET``, ``QHZD_N_EDGES``, ``QHZD_BEZIER_DEGREE``, ``QHZD_N_COEFFS``,
``QHZD_EPSILON``, ``QHZD_KP``, ``QHZD_KD``, ``QHZD_HALF_PERIOD``, ``QHZD_STABILIZED`` (0/1) and
``static const`` arrays named like the JSON keys (``qhzd_alpha[V][J][M+1]``,
``qhzd_duration[V]``, ``qhzd_t0[V]``, ``qhzd_stance[V][F]``, ``qhzd_active[V][J]``,
``qhzd_edge_source/target/kind/relabel[E]`` (kind ``QHZD_EDGE_IMPACT`` 0 or
``QHZD_EDGE_LIFTOFF`` 1), ``qhzd_q_perm``, ``qhzd_q_sign``, ``qhzd_u_perm``, ``qhzd_u_sign``,
``qhzd_foot_perm``, ``qhzd_effort_limit``, ``qhzd_joint_q_column``; the names as strings:
``qhzd_gait_name``, ``qhzd_robot_name``, ``qhzd_source_file``, ``qhzd_source_sha256``,
``qhzd_q_names``, ``qhzd_joint_names``, ``qhzd_foot_names``, ``qhzd_domain_names``); when
stabilized ``qhzd_H0[V][J][NQ]``, ``QHZD_ORBIT_SAMPLES``, ``qhzd_orbit_start[V]``,
``qhzd_orbit_count[V]`` (the samples of domain v are rows ``start .. start+count-1``),
``qhzd_orbit_s``, ``qhzd_orbit_q/dq/ddq[QHZD_ORBIT_SAMPLES][NQ]`` and, with ``Gamma``,
``QHZD_HAS_GAMMA`` and ``qhzd_Gamma[V][J][2 NQ]``.  Numbers are printed with 17 significant
digits (they read back exactly).  Names are UTF-8 (a lone surrogate as its ``surrogatepass``
bytes, a non-UTF-8 file name as its own bytes) in string literals where every byte outside
printable ASCII is a three-digit octal escape and backslash, quote and ``?`` are escaped, so the
header is pure ASCII and valid C99 (also with trigraphs on) whatever the names; its comments
show them with every character outside ``[A-Za-z0-9 _.,:+-]`` replaced by ``_``.

The JSON is pure ASCII (``\\uXXXX`` escapes).  The CSV is UTF-8 (a character that has none, a
lone surrogate, is written as its ``\\uXXXX`` text); a cell with a comma, quote or line break is
quoted (every cell of a row that has a carriage return).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import OptionsError, QuadhzdError
from .files import atomic_write, same_file
from .gaitfile import Gait
from .paths import check_output as _check_output

EXPORT_FORMAT = "quadhzd-controller"
EXPORT_VERSION = 1
FORMATS = ("json", "csv", "c-header")
SUFFIX = {"json": ".json", "csv": ".csv", "c-header": ".h"}

BEZIER_TAU = "tau = (t - t0_v) / T_v"
BEZIER_BASIS = "b_j(tau) = sum_k alpha[j][k] * C(M, k) * tau^k * (1 - tau)^(M - k)"
PD_RULE = ("u_j = -kp (q_j - b_j) - kd (dq_j - db_j/dt) on active motors, clipped to the "
           "effort limit; kp = m g h / (2 * 0.05 rad), kd = 2 sqrt(kp I_hip_pitch)")
STABILIZED_OUTPUTS = "y = H0_v (q - q*_v(s)); ydd = -2 eps yd - eps^2 y (+ Gamma_v (x - x*_v(s)))"
ORBIT_INTERPOLATION = ("q*: cubic Hermite of q with slopes dq; dq*: cubic Hermite of dq with "
                       "slopes ddq; ddq*: not-a-knot cubic spline of ddq; extrapolated")


def check_output(output, source=None):
    """``output`` as an export target, checked before any work
    (:func:`quadhzd.io.paths.check_output`): not a directory, its folder exists and is writable,
    not the input file ``source``.  Raises :class:`OptionsError` (field ``output``)."""
    return _check_output(output, "output", [source])


def _floats(a):
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise QuadhzdError("gait file: a number to export is not finite (NaN or infinity)")
    return a.tolist()


def _stabilized(gait, n_domains, nq, nu):
    """The stabilized controller's part of the document, or None (see the module doc).  Its
    shapes are the gait's (checked when the gait was built)."""
    c = gait.controller
    if c is None or c.H0 is None or c.orbit is None:
        return None
    H0, gamma = c.H0, c.Gamma
    t, dom = c.orbit.t, c.orbit.domain
    arrays = {"q": c.orbit.q, "dq": c.orbit.dq, "ddq": c.orbit.ddq}
    orbit = []
    for v in range(n_domains):
        sel = np.flatnonzero(dom == v)
        if sel.size < 4:
            raise QuadhzdError(f"{gait.source}: the recorded orbit has {sel.size} samples of "
                               f"domain {v}, need at least 4")
        s = t[sel] - t[sel[0]]
        if np.any(np.diff(s) <= 0):
            raise QuadhzdError(f"{gait.source}: orbit_t of domain {v} is not increasing")
        orbit.append({"domain": v, "s": _floats(s),
                      **{k: _floats(a[sel]) for k, a in arrays.items()}})
    return {"H0": _floats(H0), "Gamma": None if gamma is None else _floats(gamma),
            "orbit": orbit, "outputs": STABILIZED_OUTPUTS, "interpolation": ORBIT_INTERPOLATION}


def controller_doc(gait, robot=None, source=None):
    """The export document (a JSON-ready dict, see the module doc) of ``gait``; ``robot``
    (default: the built-in robot of the gait's name) gives the PD gains and effort limits;
    ``source`` the gait file (its name and sha256 are recorded: of the bytes :meth:`Gait.load`
    parsed, when ``gait`` was loaded from ``source``); a gait designed on another URDF than
    ``robot``'s (``urdf_sha256`` differs) is refused with a :class:`QuadhzdError`."""
    from ..sim.control import default_gains  # CasADi and Pinocchio: only when exporting

    if robot is None:
        from ..model.robot import BUILTINS, load_robot  # Pinocchio: only when no robot is given

        if gait.robot not in BUILTINS:  # its name may hold anything (a line break, a path)
            raise QuadhzdError(f"{gait.source}: robot {gait.robot!r} is not a built-in robot "
                               f"({', '.join(BUILTINS)}); export needs the gait's robot model")
        robot = load_robot(gait.robot)
    if gait.urdf_sha256 and gait.urdf_sha256 != robot.urdf_sha256:
        # the PD gains and effort limits would be another robot's than the gait was designed on
        raise QuadhzdError(f"{gait.source}: designed on robot {gait.robot!r} with urdf_sha256 "
                           f"{gait.urdf_sha256[:64]!r}, but the robot model loaded is "
                           f"{robot.name!r} with urdf_sha256 {robot.urdf_sha256!r}; refusing to "
                           "export gains for another robot model")
    V, nu, ncoef = gait.alpha.shape
    nq = gait.q.shape[1]
    if robot.nu != nu or robot.nq != nq:
        raise QuadhzdError(f"robot {robot.name}: {robot.nu} motors and {robot.nq} coordinates, "
                           f"the gait {nu} and {nq}")
    kp, kd = default_gains(robot)
    lay, cyc = gait.layout, gait.cycle
    joints, feet, q_names = list(lay.actuated), list(lay.feet), list(lay.q_names)
    mir = gait.mirror
    starts = np.concatenate(([0], np.flatnonzero(np.diff(gait.domain) != 0) + 1))
    domains = [{"index": v, "name": d.name, "t0": float(gait.t[starts[v]]),
                "duration": float(gait.durations[v]), "stance": [f for f in feet if f in d.stance],
                "active": [bool(a) for a in d.motor_mask()], "alpha": _floats(gait.alpha[v])}
               for v, d in enumerate(cyc.domains)]
    edges = [{"source": cyc.index(e.source), "target": cyc.index(e.target),
              "kind": "impact" if e.strike else "liftoff", "feet": list(e.strike) + list(e.lift),
              "relabel": bool(e.relabel)} for e in sorted(cyc.edges, key=lambda e: cyc.index(e.source))]
    file_info = {"file": None, "sha256": None}
    if source is not None:
        # the sha256 of the bytes the gait was parsed from (Gait.load reads the file once), not
        # of the path read again: a file replaced meanwhile would give the other file's hash
        sha = getattr(gait, "source_sha256", None)
        if sha is None or not same_file(source, gait.source):  # a gait not loaded from source
            sha = hashlib.sha256(Path(source).read_bytes()).hexdigest()
        file_info = {"file": Path(source).name, "sha256": sha}
    stab = _stabilized(gait, V, nq, nu)
    return {
        "format": EXPORT_FORMAT, "format_version": EXPORT_VERSION,
        "source": {**file_info, "robot": gait.robot, "urdf_sha256": gait.urdf_sha256,
                   "gait": gait.gait, "gait_format_version": gait.format_version,
                   "created": gait.provenance.created, "exported_by": f"quadhzd {__version__}"},
        "robot": {"name": robot.name, "urdf_sha256": robot.urdf_sha256,
                  "effort_limit": _floats(np.broadcast_to(robot.effort_limit, (nu,)))},
        "q_names": q_names, "joints": joints,
        "joint_q_columns": [int(c) for c in gait.actuated_q_columns()], "feet": feet,
        "half_period": float(sum(d["duration"] for d in domains)),
        "speed": gait.solve.speed, "mean_speed": gait.mean_speed,
        "bezier": {"degree": ncoef - 1, "tau": BEZIER_TAU, "basis": BEZIER_BASIS},
        "domains": domains, "edges": edges,
        "mirror": {**mir.as_dict(),
                   "joints": [{"joint": joints[j], "from": joints[int(mir.u_perm[j])],
                               "sign": float(mir.u_sign[j])} for j in range(nu)],
                   "feet": [{"foot": feet[i], "from": feet[int(mir.foot_perm[i])]}
                            for i in range(len(feet))]},
        "epsilon": float(gait.epsilon),
        "controller": "stabilized" if stab else "nominal",
        "pd": {"kp": kp, "kd": kd, "rule": PD_RULE},
        "stabilized": stab,
    }


# --------------------------------------------------------------------------- JSON
def _json(obj, indent=0):
    """JSON with objects indented and lists of numbers on one line (rows of a matrix one per
    line)."""
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_json(v, indent + 2)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj and any(isinstance(x, (dict, list)) for x in obj):
        return "[\n" + ",\n".join(inner + _json(x, indent + 2) for x in obj) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False, separators=(", ", ": "))


def to_json(doc):
    return _json(doc) + "\n"


# --------------------------------------------------------------------------- CSV
def to_csv(doc):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    # the minimal quoting does not quote a lone carriage return (not in the line terminator)
    quoted = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_ALL)
    w.writerow(["field", "domain", "name", "i", "k", "value"])

    def row(field, value, domain="", name="", i="", k=""):
        cells = [field, domain, name, i, k, repr(value) if isinstance(value, float) else
                 int(value) if isinstance(value, bool) else value]
        (quoted if any(isinstance(c, str) and "\r" in c for c in cells) else w).writerow(cells)

    src = doc["source"]
    for field, value in (("format", doc["format"]), ("format_version", doc["format_version"]),
                         ("robot", src["robot"]), ("gait", src["gait"]),
                         ("source_file", src["file"] or ""), ("source_sha256", src["sha256"] or ""),
                         ("urdf_sha256", src["urdf_sha256"]), ("controller", doc["controller"]),
                         ("degree", doc["bezier"]["degree"]), ("epsilon", doc["epsilon"]),
                         ("kp", doc["pd"]["kp"]), ("kd", doc["pd"]["kd"]),
                         ("half_period", doc["half_period"]),
                         ("n_domains", len(doc["domains"]))):
        row(field, value)
    joints, feet, q_names = doc["joints"], doc["feet"], doc["q_names"]
    for c, n in enumerate(q_names):
        row("q_name", n, name=n, i=c)
    for j, n in enumerate(joints):
        row("joint", doc["joint_q_columns"][j], name=n, i=j)
    for i, n in enumerate(feet):
        row("foot", n, name=n, i=i)
    for j, lim in enumerate(doc["robot"]["effort_limit"]):
        row("effort_limit", lim, name=joints[j], i=j)
    for d in doc["domains"]:
        v = d["index"]
        row("domain_name", d["name"], domain=v, name=d["name"])
        row("t0", d["t0"], domain=v)
        row("duration", d["duration"], domain=v)
        for i, f in enumerate(feet):
            row("stance", f in d["stance"], domain=v, name=f, i=i)
        for j, a in enumerate(d["active"]):
            row("active", a, domain=v, name=joints[j], i=j)
        for j, coefs in enumerate(d["alpha"]):
            for k, a in enumerate(coefs):
                row("alpha", a, domain=v, name=joints[j], i=j, k=k)
    for e, edge in enumerate(doc["edges"]):
        row("edge", edge["relabel"], domain=edge["source"], name=edge["kind"], i=e,
            k=edge["target"])
        for f in edge["feet"]:
            row("edge_foot", 1, domain=edge["source"], name=f, i=e)
    mir = doc["mirror"]
    for key, names in (("q_perm", q_names), ("q_sign", q_names), ("u_perm", joints),
                       ("u_sign", joints), ("foot_perm", feet)):
        for i, x in enumerate(mir[key]):
            row(f"mirror_{key}", x, name=names[i], i=i)
    stab = doc["stabilized"]
    if stab:
        for key in ("H0", "Gamma"):
            for v, mat in enumerate(stab[key] or []):
                for j, r in enumerate(mat):
                    for k, x in enumerate(r):
                        row(key, x, domain=v, name=joints[j], i=j, k=k)
        for o in stab["orbit"]:
            v = o["domain"]
            for i, s in enumerate(o["s"]):
                row("orbit_s", s, domain=v, i=i)
            for key in ("q", "dq", "ddq"):
                for i, r in enumerate(o[key]):
                    for c, x in enumerate(r):
                        row(f"orbit_{key}", x, domain=v, name=q_names[c], i=i, k=c)
    return buf.getvalue()


# --------------------------------------------------------------------------- C header
def _c_num(x):
    if isinstance(x, bool):
        return str(int(x))
    if isinstance(x, int):
        return str(x)
    return f"{float(x):.17g}"  # finite: _floats rejected the others


def _c_init(value):
    if isinstance(value, list):
        return "{" + ", ".join(_c_init(x) for x in value) + "}"
    return _c_num(value)


def text_bytes(s):
    """``s`` as UTF-8 bytes, whatever it holds: the characters a non-UTF-8 file name was
    decoded to (``surrogateescape``) give back its bytes, other lone surrogates their
    ``surrogatepass`` bytes.  ``bytes.decode("utf-8", "surrogatepass")`` (or, when that fails,
    ``"surrogateescape"``) gives ``s`` back."""
    s = str(s)
    try:
        return s.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:
        return s.encode("utf-8", "surrogatepass")


_C_PLAIN = frozenset(range(0x20, 0x7F)) - {ord("\\"), ord('"'), ord("?")}


def _c_str(s):
    """A C99 string literal of ``s`` (:func:`text_bytes`): printable ASCII as is, backslash,
    quote and ``?`` escaped (no trigraph can form), every other byte a three-digit octal escape
    (which cannot run into the next character).  The literal is pure ASCII."""
    out = []
    for b in text_bytes(s):
        if b in _C_PLAIN:
            out.append(chr(b))
        elif b in (ord("\\"), ord('"'), ord("?")):
            out.append("\\" + chr(b))
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def _c_comment(s):
    """``s`` for a C comment: every character outside ``[A-Za-z0-9 _.,:+-]`` becomes ``_``, so
    no ``*/``, line break, trigraph or non-ASCII byte reaches the header (the exact text is in a
    string constant)."""
    return re.sub(r"[^A-Za-z0-9 _.,:+-]", "_", str(s)) or "_"


_C_DEFINES = ("QHZD_FORMAT_VERSION", "QHZD_N_DOMAINS", "QHZD_N_JOINTS", "QHZD_NQ", "QHZD_N_FEET",
              "QHZD_N_EDGES", "QHZD_BEZIER_DEGREE", "QHZD_N_COEFFS", "QHZD_EDGE_IMPACT",
              "QHZD_EDGE_LIFTOFF", "QHZD_STABILIZED", "QHZD_EPSILON", "QHZD_KP", "QHZD_KD",
              "QHZD_HALF_PERIOD", "QHZD_HAS_GAMMA", "QHZD_ORBIT_SAMPLES")


def to_c_header(doc, guard="QHZD_CONTROLLER_H"):
    """The C99 header of ``doc``.  Every name reaches it as an escaped string literal
    (:func:`_c_str`); comments hold only sanitized text (:func:`_c_comment`).  ``guard`` must be
    a C identifier other than the header's macros."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", str(guard)) or guard in _C_DEFINES:
        raise OptionsError("guard", f"guard: expected a C identifier other than the header's "
                                    f"macros, got {guard!r}")
    lines = []
    src = doc["source"]
    V, J, nq, F = len(doc["domains"]), len(doc["joints"]), len(doc["q_names"]), len(doc["feet"])
    M = int(doc["bezier"]["degree"])
    lines += [f"/* quadhzd controller export (format {_c_comment(doc['format'])} version "
              f"{int(doc['format_version'])}): gait {_c_comment(src['gait'])} on robot "
              f"{_c_comment(src['robot'])}, from {_c_comment(src['file'] or '-')} (sha256 "
              f"{_c_comment(src['sha256'] or '-')}); the exact names are the qhzd_*_name "
              "strings. */",
              "/* Layout and rules: the module docstring of quadhzd.io.export; " +
              BEZIER_BASIS + ", " + BEZIER_TAU + ". */",
              f"#ifndef {guard}", f"#define {guard}", ""]

    def define(name, value):
        lines.append(f"#define {name} {value}")

    def string(name, value):
        lines.append(f"static const char {name}[] = {_c_str(value)};")

    def array(ctype, name, dims, value):
        lines.append(f"static const {ctype} {name}{''.join(f'[{d}]' for d in dims)} = "
                     f"{_c_init(value)};")

    def strings(name, values):
        lines.append(f"static const char *const {name}[{len(values)}] = "
                     "{" + ", ".join(_c_str(s) for s in values) + "};")

    for name, value in (("QHZD_FORMAT_VERSION", doc["format_version"]), ("QHZD_N_DOMAINS", V),
                        ("QHZD_N_JOINTS", J), ("QHZD_NQ", nq), ("QHZD_N_FEET", F),
                        ("QHZD_N_EDGES", len(doc["edges"])), ("QHZD_BEZIER_DEGREE", M),
                        ("QHZD_N_COEFFS", M + 1), ("QHZD_EDGE_IMPACT", 0),
                        ("QHZD_EDGE_LIFTOFF", 1),
                        ("QHZD_STABILIZED", int(doc["controller"] == "stabilized"))):
        define(name, int(value))
    for name, value in (("QHZD_EPSILON", doc["epsilon"]), ("QHZD_KP", doc["pd"]["kp"]),
                        ("QHZD_KD", doc["pd"]["kd"]), ("QHZD_HALF_PERIOD", doc["half_period"])):
        define(name, f"({_c_num(value)})")
    lines.append("")
    string("qhzd_gait_name", src["gait"])
    string("qhzd_robot_name", src["robot"])
    string("qhzd_source_file", src["file"] or "")
    string("qhzd_source_sha256", src["sha256"] or "")
    strings("qhzd_q_names", doc["q_names"])
    strings("qhzd_joint_names", doc["joints"])
    strings("qhzd_foot_names", doc["feet"])
    strings("qhzd_domain_names", [d["name"] for d in doc["domains"]])
    array("int", "qhzd_joint_q_column", ["QHZD_N_JOINTS"], doc["joint_q_columns"])
    array("double", "qhzd_effort_limit", ["QHZD_N_JOINTS"], doc["robot"]["effort_limit"])
    array("double", "qhzd_t0", ["QHZD_N_DOMAINS"], [d["t0"] for d in doc["domains"]])
    array("double", "qhzd_duration", ["QHZD_N_DOMAINS"], [d["duration"] for d in doc["domains"]])
    array("int", "qhzd_stance", ["QHZD_N_DOMAINS", "QHZD_N_FEET"],
          [[int(f in d["stance"]) for f in doc["feet"]] for d in doc["domains"]])
    array("int", "qhzd_active", ["QHZD_N_DOMAINS", "QHZD_N_JOINTS"],
          [[int(a) for a in d["active"]] for d in doc["domains"]])
    array("double", "qhzd_alpha", ["QHZD_N_DOMAINS", "QHZD_N_JOINTS", "QHZD_N_COEFFS"],
          [d["alpha"] for d in doc["domains"]])
    edges = doc["edges"]
    array("int", "qhzd_edge_source", ["QHZD_N_EDGES"], [e["source"] for e in edges])
    array("int", "qhzd_edge_target", ["QHZD_N_EDGES"], [e["target"] for e in edges])
    array("int", "qhzd_edge_kind", ["QHZD_N_EDGES"],
          [int(e["kind"] == "liftoff") for e in edges])
    array("int", "qhzd_edge_relabel", ["QHZD_N_EDGES"], [int(e["relabel"]) for e in edges])
    mir = doc["mirror"]
    array("int", "qhzd_q_perm", ["QHZD_NQ"], mir["q_perm"])
    array("double", "qhzd_q_sign", ["QHZD_NQ"], mir["q_sign"])
    array("int", "qhzd_u_perm", ["QHZD_N_JOINTS"], mir["u_perm"])
    array("double", "qhzd_u_sign", ["QHZD_N_JOINTS"], mir["u_sign"])
    array("int", "qhzd_foot_perm", ["QHZD_N_FEET"], mir["foot_perm"])
    stab = doc["stabilized"]
    if stab:
        lines.append("")
        array("double", "qhzd_H0", ["QHZD_N_DOMAINS", "QHZD_N_JOINTS", "QHZD_NQ"], stab["H0"])
        if stab["Gamma"] is not None:
            define("QHZD_HAS_GAMMA", 1)
            array("double", "qhzd_Gamma", ["QHZD_N_DOMAINS", "QHZD_N_JOINTS", "2 * QHZD_NQ"],
                  stab["Gamma"])
        counts = [len(o["s"]) for o in stab["orbit"]]
        define("QHZD_ORBIT_SAMPLES", sum(counts))
        array("int", "qhzd_orbit_start", ["QHZD_N_DOMAINS"],
              [int(x) for x in np.concatenate([[0], np.cumsum(counts)[:-1]])])
        array("int", "qhzd_orbit_count", ["QHZD_N_DOMAINS"], counts)
        array("double", "qhzd_orbit_s", ["QHZD_ORBIT_SAMPLES"],
              [s for o in stab["orbit"] for s in o["s"]])
        for key in ("q", "dq", "ddq"):
            array("double", f"qhzd_orbit_{key}", ["QHZD_ORBIT_SAMPLES", "QHZD_NQ"],
                  [r for o in stab["orbit"] for r in o[key]])
    lines += ["", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def _guard(path):
    """The include guard of a header written to ``path``: ``QHZD_`` and its file name, every
    character outside ``[A-Za-z0-9]`` an underscore (``_H`` appended when that is one of the
    header's macros)."""
    guard = "QHZD_" + re.sub(r"[^A-Za-z0-9]", "_", Path(path).name).upper()
    while guard in _C_DEFINES:
        guard += "_H"
    return guard


def render(doc, fmt, output="controller.h"):
    """The text of ``doc`` in format ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "json":
        return to_json(doc)
    if fmt == "csv":
        return to_csv(doc)
    if fmt == "c-header":
        return to_c_header(doc, _guard(output))
    raise OptionsError("fmt", f"fmt: expected one of {', '.join(FORMATS)}, got {fmt!r}")


def export_gait(source, output, fmt="json", robot=None):
    """Write the controller export of the gait file ``source`` to ``output`` (atomically);
    returns ``(path, doc)``.  The output is checked first (:func:`check_output`), the input is
    never overwritten."""
    if fmt not in FORMATS:
        raise OptionsError("fmt", f"fmt: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    out = check_output(output, source)
    gait = Gait.load(source)
    doc = controller_doc(gait, robot=robot, source=source)
    data = render(doc, fmt, out).encode("utf-8", "backslashreplace")  # lone surrogates as text
    atomic_write(out, lambda fh: fh.write(data))
    return out, doc
