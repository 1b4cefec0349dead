"""The stored dictionary of a gait file (``meta_json`` and the controller's arrays) and the typed
parts of :class:`quadhzd.io.gaitfile.Gait`, both ways; the only module that reads or writes it.

Three layouts of ``meta_json`` are read (see :mod:`quadhzd.io.gaitfile` for the format):

* version 3 (written): one object per typed part, ``layout``, ``cycle``, ``mirror``,
  ``domains`` (the timing), ``solve``, ``controller``, ``provenance``, ``other``;
* versions 1 and 2, the *flat* layout: ``q_names``, ``actuated``, ..., ``relabel``, ``speed``,
  ``solver``, ``law``, ``stability``, ``created``, ... side by side (version 1 without ``cycle``
  and ``foot_frames``, filled in on reading).

A version-3 file is read by laying it out flat (:func:`flatten_v3`) and checking the flat form
with the messages of the old one, naming each key by its version-3 path; the flat form is also
:attr:`Gait.meta`, the view of the typed parts that code written against versions 1 and 2 reads
(``meta["domains"]``, ``meta["stability"]``, ...) until it reads the parts.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from .._version import __version__
from ..errors import GaitFileError
from .checks import check_finite, fail, json_kind, plain_json
from .numbers import MAX_MAGNITUDE, NumberError, parse_number, strict_dumps
from .parts import (
    CONTROLLER_ARRAYS,
    MAX_EFFORT,
    MAX_MU,
    MAX_SPEED,
    ORBIT_ARRAYS,
    SOLVER_TIMES,
    Layout,
    Provenance,
    RecordedOrbit,
    SolveInfo,
    StabilizedController,
    now,
)

if TYPE_CHECKING:  # the names of the hints only (CasADi and Pinocchio load with them)
    from ..hybrid import GaitCycle
    from .gaitfile import Gait

FORMAT_VERSION = 3  # written; read: SUPPORTED_VERSIONS
SUPPORTED_VERSIONS = (1, 2, 3)
# the archive's required fields: scalars (their kinds) and the arrays of the rows
SCALARS = {"format_version": "int", "robot": "str", "urdf_sha256": "str", "gait": "str",
           "epsilon": "float", "meta_json": "str"}
ARRAYS = ("t", "q", "dq", "ddq", "u", "domain", "lam", "alpha")
REQUIRED_FIELDS = tuple(SCALARS) + ARRAYS
REQUIRED_META = ("q_names", "actuated", "feet", "joint_groups", "domains", "edges", "relabel",
                 "speed", "mean_speed", "step_period", "mu", "solver", "transcription",
                 "quadhzd_version", "created")
# every name of a controller's array in a gait file
CONTROLLER_EXTRAS = ("H0",) + ORBIT_ARRAYS + tuple(k for k in CONTROLLER_ARRAYS if k != "H0") + (
    "orbit_u", "bmi_log_json")
# the flat keys the typed parts hold (any other is kept in Gait.other)
PART_KEYS = ("q_names", "actuated", "feet", "joint_groups", "joint_feet", "domains", "edges", "relabel",
             "speed", "mean_speed", "step_period", "mu", "transcription", "effort_limit", "options",
             "options_digest", "solver_options", "solver", "summary", "cycle", "foot_frames", "provenance",
             "library", "interpolated", "created", "quadhzd_version", "law", "stability")
# a flat key -> its path in a version-3 meta_json (the flat keys not here are derived: edges)
V3_PATHS = {
    "q_names": "layout.q_names", "actuated": "layout.actuated", "feet": "layout.feet",
    "joint_groups": "layout.joint_groups", "joint_feet": "layout.joint_feet", "foot_frames": "layout.foot_frames",
    "cycle": "cycle", "relabel": "mirror", "domains": "domains", "step_period": "step_period",
    "mean_speed": "mean_speed", "speed": "solve.speed", "mu": "solve.mu", "transcription": "solve.transcription",
    "effort_limit": "solve.effort_limit", "options": "solve.options", "options_digest": "solve.options_digest",
    "solver_options": "solve.solver_options", "solver": "solve.solver", "summary": "solve.summary",
    "law": "controller.law", "stability": "controller.certificate", "created": "provenance.created",
    "quadhzd_version": "provenance.quadhzd_version", "provenance": "provenance.build",
    "library": "provenance.library", "interpolated": "provenance.interpolated",
}
V3_SECTIONS = ("layout", "cycle", "mirror", "domains", "step_period", "mean_speed", "solve", "controller",
               "provenance", "other")
Label = Callable[[str], str]  # a flat key -> how a message names it


def flat_label(key: str) -> str:
    return key


def v3_label(key: str) -> str:
    head, _, rest = key.partition(".")
    path = "cycle.edges" if head == "edges" else V3_PATHS.get(head)
    if path is None:
        return f"other.{key}"
    return f"{path}.{rest}" if rest else path


# ------------------------------------------------------------------------ the flat checks
def _meta_number(src: str, where: str, value: object, low: float | None = None, high: float | None = None,
                 above: bool = False) -> float:
    """A number of meta_json (:func:`~quadhzd.io.numbers.parse_number`), or a one-line error."""
    try:
        return parse_number(value, low, high, above=above)
    except NumberError as exc:
        fail(src, f"{where} must be {exc.expected}, got {exc.got}")


def _is_perm(values: object, n: int) -> bool:
    try:
        ints = [int(v) for v in values]  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        return False
    return len(ints) == n and sorted(ints) == list(range(n)) and all(
        float(v) == int(v) for v in values)  # type: ignore[attr-defined]


def check_mirror(src: str, where: str, rel: object, nq: int, nu: int, n_feet: int) -> None:
    """The left/right mirror ``rel`` (the dict of :meth:`~quadhzd.model.mirror.Mirror.as_dict`):
    signed permutations of the ``nq`` coordinates and the ``nu`` motors and a permutation of the
    feet, each an involution."""
    if not isinstance(rel, Mapping):
        fail(src, f"{where} must be an object")
    for perm, sign, n in (("q_perm", "q_sign", nq), ("u_perm", "u_sign", nu), ("foot_perm", None, n_feet)):
        if perm not in rel or not _is_perm(rel[perm], n):
            fail(src, f"{where[:-1]}.{perm}' must be a permutation of 0..{n - 1}")
        p = np.asarray(rel[perm], dtype=int)
        if sign is None:
            if not np.array_equal(p[p], np.arange(n)):
                fail(src, f"{where[:-1]}.{perm}' is not an involution")
            continue
        s = rel.get(sign)
        if not isinstance(s, (list, tuple, np.ndarray)) or len(s) != n or not all(
                isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and x in (-1, 1)
                for x in s):
            fail(src, f"{where[:-1]}.{sign}' must be a list of {n} signs (+1/-1)")
        s = np.asarray(s, dtype=float)
        if not (np.array_equal(p[p], np.arange(n)) and np.all(s * s[p] == 1)):
            fail(src, f"{where[:-1]}.{perm}'/'{sign}' is not an involution")


def check_flat(src: str, meta: dict[str, Any], nq: int, nu: int, n_feet: int, n_domains: int,
               label: Label = flat_label) -> None:
    """Validate the flat dict's structure against the sizes of the arrays; a one-line
    GaitFileError on the first problem, naming the key as ``label`` does."""
    L = label
    for key in REQUIRED_META:
        if key not in meta:
            fail(src, f"field 'meta_json' lacks key '{L(key)}'")

    def names(key: str, n: int) -> None:
        val = meta[key]
        if not isinstance(val, list) or len(val) != n or not all(isinstance(s, str) for s in val):
            fail(src, f"meta '{L(key)}' must be a list of {n} strings")

    names("q_names", nq)
    names("actuated", nu)
    names("feet", n_feet)
    feet = meta["feet"]
    groups = meta["joint_groups"]
    if not isinstance(groups, dict):
        fail(src, f"meta '{L('joint_groups')}' must be an object of index lists")
    for gname, idx in groups.items():
        if not isinstance(idx, list) or not all(
                isinstance(i, int) and not isinstance(i, bool) and 0 <= i < nu for i in idx):
            fail(src, f"meta '{L('joint_groups')}.{gname}' must list actuated indices 0..{nu - 1}")
    if meta.get("joint_feet") is not None:
        jf = meta["joint_feet"]
        if not isinstance(jf, list) or len(jf) != nu or not all(f in feet for f in jf):
            fail(src, f"meta '{L('joint_feet')}' must list {nu} names from meta '{L('feet')}'")
    doms = meta["domains"]
    if not isinstance(doms, list) or len(doms) != n_domains:
        fail(src, f"meta '{L('domains')}' must be a list of {n_domains} domains (alpha has "
                  f"V={n_domains})")
    for v, d in enumerate(doms):
        where = f"meta '{L('domains')}[{v}]'"
        if not isinstance(d, dict):
            fail(src, f"{where} must be an object")
        for key in ("name", "stance", "t0", "duration", "actuated"):
            if key not in d:
                fail(src, f"{where} lacks key '{key}'")
        if not isinstance(d["stance"], list) or not all(f in feet for f in d["stance"]):
            fail(src, f"{where}.stance must list names from meta '{L('feet')}' {feet}")
        _meta_number(src, f"{where}.duration", d["duration"], 0.0, MAX_MAGNITUDE, above=True)
        _meta_number(src, f"{where}.t0", d["t0"], -MAX_MAGNITUDE, MAX_MAGNITUDE)
        act = d["actuated"]
        if not isinstance(act, list) or len(act) != nu or not all(isinstance(a, bool) for a in act):
            fail(src, f"{where}.actuated must be a list of {nu} booleans")
        if d.get("nodes") is not None and (isinstance(d["nodes"], bool) or not isinstance(d["nodes"], int)
                                           or d["nodes"] < 1):
            fail(src, f"{where}.nodes must be an integer >= 1, got {d['nodes']!r:.40}")
    if not isinstance(meta["edges"], list):
        fail(src, f"meta '{L('edges')}' must be a list")
    for e, edge in enumerate(meta["edges"]):
        where = f"meta '{L('edges')}[{e}]'"
        if not isinstance(edge, dict) or not all(
                k in edge for k in ("source", "target", "kind", "feet", "relabel")):
            fail(src, f"{where} must have keys source, target, kind, feet, relabel")
        for end in ("source", "target"):
            i = edge[end]
            if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n_domains:
                fail(src, f"{where}.{end} must be a domain index 0..{n_domains - 1}")
        if edge["kind"] not in ("impact", "liftoff"):
            fail(src, f"{where}.kind is {edge['kind']!r}, expected 'impact' or 'liftoff'")
        if not isinstance(edge["feet"], list) or not all(f in feet for f in edge["feet"]):
            fail(src, f"{where}.feet must list names from meta '{L('feet')}'")
        if not isinstance(edge["relabel"], bool):
            fail(src, f"{where}.relabel must be true or false")
    check_mirror(src, f"meta '{L('relabel')}'", meta["relabel"], nq, nu, n_feet)
    for key in ("speed", "mean_speed"):
        _meta_number(src, f"meta '{L(key)}'", meta[key], -MAX_SPEED, MAX_SPEED)
    _meta_number(src, f"meta '{L('step_period')}'", meta["step_period"], -MAX_MAGNITUDE, MAX_MAGNITUDE)
    try:
        parse_number(meta["mu"], 0.0, MAX_MU, above=True)
    except NumberError as exc:
        fail(src, f"meta '{L('mu')}' must be a friction coefficient > 0 and <= {MAX_MU:g}, got {exc.got}")
    if meta.get("effort_limit") is not None:
        lim = meta["effort_limit"]
        what = f"meta '{L('effort_limit')}' (a number or a list of {nu} numbers, N m)"
        if isinstance(lim, list) and len(lim) != nu:
            fail(src, f"{what} is a list of {len(lim)}")
        for j, x in enumerate(lim if isinstance(lim, list) else [lim]):
            where = (what.replace(f"'{L('effort_limit')}'", f"'{L('effort_limit')}'[{j}]")
                     if isinstance(lim, list) else what)
            if isinstance(x, str):  # a JSON number, not a string that reads as one
                fail(src, f"{where} must be a number, got the string {x[:40]!r}")
            _meta_number(src, where, x, 0.0, MAX_EFFORT, above=True)
    if not isinstance(meta["solver"], dict) or not {"status", "success"} <= set(meta["solver"]):
        fail(src, f"meta '{L('solver')}' must be an object with at least 'status' and 'success'")
    for key in ("transcription", "quadhzd_version", "created"):
        if not isinstance(meta[key], str):
            fail(src, f"meta '{L(key)}' must be a string")
    if meta.get("foot_frames") is not None:
        ff = meta["foot_frames"]
        if not isinstance(ff, dict) or sorted(ff) != sorted(feet) or not all(
                isinstance(v, str) and v for v in ff.values()):
            fail(src, f"meta '{L('foot_frames')}' must map each of meta '{L('feet')}' {feet} to a frame name")


def _rows(a: int, b: int) -> str:
    return f"row {a}" if a == b else f"rows {a}-{b}"


def check_grid(src: str, t: np.ndarray, domain: np.ndarray, durations: list[float], t0s: list[float] | None,
               edges: list[tuple[int, int]] | None, where: Callable[[int], str]) -> None:
    """The time grid and the domains agree: each domain's rows are one block of at least two rows
    (both endpoints), the blocks in cycle order 0, 1, ..., V-1 (the edge out of domain v goes to
    v + 1, the last back to 0), time strictly increasing within a block (equal only at a
    boundary's two rows), and each domain's duration (and ``t0``, when stored) those of its block,
    so that the durations sum to ``t[-1] - t[0]``.  ``where(v)`` names domain v's entry."""
    n = len(durations)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(domain) != 0) + 1))
    ends = np.concatenate((starts[1:] - 1, [domain.size - 1]))
    order = [int(domain[i]) for i in starts]
    for k, v in enumerate(order):
        if v in order[:k]:
            first = order.index(v)
            fail(src, f"field 'domain': domain {v} has two blocks of rows ({_rows(starts[first], ends[first])} "
                      f"and {_rows(starts[k], ends[k])}); expected the rows of each domain together")
    for k, v in enumerate(order):
        if v != k:
            if k < n and k not in order:
                fail(src, f"field 'domain': domain {k} has no rows; expected every domain of meta 'domains' "
                          f"with at least two rows, in cycle order 0..{n - 1}")
            fail(src, f"field 'domain': domain {v} comes where domain {k} should ({_rows(starts[k], ends[k])}); "
                      f"expected the domains in cycle order 0..{n - 1}")
    if len(order) < n:
        fail(src, f"field 'domain': domain {len(order)} has no rows; expected every domain of meta 'domains' "
                  f"with at least two rows, in cycle order 0..{n - 1}")
    for e, (source, target) in enumerate(edges or []):
        if target != (source + 1) % n:
            fail(src, f"meta 'edges[{e}]' goes from domain {source} to {target}; expected "
                      f"{(source + 1) % n}, the next domain of the cycle")
    for v, (a, b) in enumerate(zip(starts, ends)):
        if b == a:
            fail(src, f"field 'domain': domain {v} has one row ({a}); expected at least two (its endpoints)")
    tol = 1e-9 * max(1.0, float(np.abs(t).max()))
    for v, (a, b) in enumerate(zip(starts, ends)):
        dt = np.diff(t[a:b + 1])
        if (dt <= 0).any():
            i = a + int(np.flatnonzero(dt <= 0)[0])
            fail(src, f"field 't': t[{i}] = {t[i]:.6g} and t[{i + 1}] = {t[i + 1]:.6g} inside domain {v}; "
                      "expected time strictly increasing within a domain")
        span = float(t[b] - t[a])
        if abs(float(durations[v]) - span) > tol:
            fail(src, f"{where(v)}.duration {durations[v]:.6g} s differs from its rows' time "
                      f"span t[{b}] - t[{a}] = {span:.6g} s; expected the durations to sum to the time grid")
        if t0s is not None and abs(float(t0s[v]) - float(t[a])) > tol:
            fail(src, f"{where(v)}.t0 {t0s[v]:.6g} s differs from its first row's time "
                      f"t[{a}] = {float(t[a]):.6g} s")
        if v + 1 < len(starts) and t[starts[v + 1]] != t[b]:
            fail(src, f"field 't': t[{b}] = {t[b]:.6g} ends domain {v} but domain {v + 1} starts at "
                      f"t[{b + 1}] = {t[b + 1]:.6g}; expected a boundary's two rows at one time")


# ----------------------------------------------------------------------------- the cycle
def parse_cycle(src: str, data: object, label: Label = flat_label) -> GaitCycle:
    """The :class:`~quadhzd.hybrid.GaitCycle` of meta ``cycle`` (GaitFileError naming the file)."""
    from ..hybrid import GaitCycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap

    try:
        return GaitCycle.from_dict(data)  # type: ignore[arg-type]  # from_dict checks the type
    except ValueError as exc:  # CycleError
        fail(src, f"meta '{label('cycle')}': {exc}")


def cycle_mismatch(cycle: GaitCycle, stances: list[list[str]], masks: list[list[bool]]) -> str | None:
    """Why ``cycle`` does not describe domains of these stance feet and motor masks, or None."""
    if len(cycle.domains) != len(stances):
        return f"has {len(cycle.domains)} domains, the file {len(stances)}"
    for v, (d, st, mask) in enumerate(zip(cycle.domains, stances, masks)):
        if sorted(d.stance) != sorted(st):
            return f"domain {v} ({d.name}) stands on {list(d.stance)}, meta 'domains[{v}]' on {st}"
        if d.motor_mask().tolist() != list(mask):
            return f"domain {v} ({d.name}) has other motors on than meta 'domains[{v}].actuated'"
    return None


def _derived_cycle(name: str, meta: dict[str, Any]) -> GaitCycle:
    """The cycle the flat ``domains`` and ``edges`` describe (a file that stores none and whose
    gait name is no built-in cycle of its domains): a foot of an edge that stands in the source
    domain lifts, any other strikes (unless the edge says which)."""
    from ..hybrid import GaitCycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap

    doms = meta["domains"]
    names = [d["name"] for d in doms]
    edges = []
    for e in meta["edges"]:
        stance = doms[e["source"]]["stance"]
        strike = e.get("strike", [f for f in e["feet"] if f not in stance])
        lift = e.get("lift", [f for f in e["feet"] if f in stance])
        edges.append({"source": names[e["source"]], "target": names[e["target"]], "strike": strike,
                      "lift": lift, "relabel": e["relabel"]})
    return GaitCycle.from_dict({"name": name, "domains": [{"name": d["name"], "stance": d["stance"],
                                                           "actuated": d["actuated"]} for d in doms],
                                "edges": edges})


def stored_cycle(src: str, meta: dict[str, Any], gait_name: str, label: Label = flat_label) -> GaitCycle:
    """The gait's cycle: meta ``cycle`` checked against meta ``domains``; for a file without
    one (format 1), the built-in cycle of its gait name when that cycle matches its domains,
    else the cycle its domains and edges describe."""
    stances = [d["stance"] for d in meta["domains"]]
    masks = [d["actuated"] for d in meta["domains"]]
    if meta.get("cycle") is not None:
        cycle = parse_cycle(src, meta["cycle"], label)
        why = cycle_mismatch(cycle, stances, masks)
        if why:
            fail(src, f"meta '{label('cycle')}' {why}")
        return cycle
    from ..hybrid import GAITS, builtin_cycle  # loads Pinocchio, CasADi: import quadhzd.io stays cheap

    if gait_name in GAITS:
        cycle = builtin_cycle(gait_name)
        if cycle_mismatch(cycle, stances, masks) is None:
            return cycle
    try:
        return _derived_cycle(gait_name, meta)
    except ValueError as exc:  # CycleError
        why = ("its gait name is not a built-in gait" if gait_name not in GAITS else
               f"the built-in {gait_name} cycle does not match its domains")
        fail(src, f"stores no cycle (meta 'cycle'), {why}, and its domains and edges make no cycle "
                  f"({str(exc).removeprefix('cycle')[:200].strip()})")


def default_foot_frames(robot: str, feet: list[str]) -> dict[str, str] | None:
    """The foot frames of a built-in robot of that name (for a file that does not store them)."""
    from ..model.robot import BUILTINS  # loads Pinocchio: import quadhzd.io stays cheap

    spec = BUILTINS.get(robot)
    if spec is not None and sorted(spec.feet) == sorted(feet):
        return {f: spec.feet[f] for f in feet}
    return None


# ------------------------------------------------------------------- version 3 <-> flat
def _section(src: str, meta: Mapping[str, Any], key: str, required: bool = True) -> dict[str, Any] | None:
    value = meta.get(key)
    if value is None:
        if required:
            fail(src, f"field 'meta_json' lacks key '{key}'")
        return None
    if not isinstance(value, dict):
        fail(src, f"meta '{key}' must be an object, got {json_kind(value)}")
    return value


def flatten_v3(src: str, meta: Mapping[str, Any]) -> dict[str, Any]:
    """A version-3 ``meta_json`` laid out flat (the keys of versions 1 and 2): the form the
    checks read; messages name the keys by :func:`v3_label`."""
    unknown = sorted(set(meta) - set(V3_SECTIONS))
    if unknown:
        fail(src, f"field 'meta_json' has the unknown key '{unknown[0][:40]}' (expected "
                  f"{', '.join(V3_SECTIONS)}; keys of no part go into 'other')")
    layout = _section(src, meta, "layout")
    solve = _section(src, meta, "solve")
    prov = _section(src, meta, "provenance")
    ctl = _section(src, meta, "controller", required=False) or {}
    other = _section(src, meta, "other", required=False) or {}
    assert layout is not None and solve is not None and prov is not None
    clash = sorted(set(other) & set(PART_KEYS))
    if clash:
        fail(src, f"meta 'other.{clash[0]}' is the key of a part ({v3_label(clash[0])}), not another key")
    for part, entries in (("layout", layout), ("solve", solve), ("provenance", prov), ("controller", ctl)):
        known = {path.partition(".")[2] for path in V3_PATHS.values() if path.startswith(part + ".")}
        known |= {"nodes"} if part == "solve" else set()
        unknown = sorted(set(entries) - known)
        if unknown:
            fail(src, f"meta '{part}.{unknown[0][:40]}' is not a key of {part} (expected {', '.join(sorted(known))})")
    flat: dict[str, Any] = {}
    for key, path in V3_PATHS.items():
        section, _, name = path.partition(".")
        holder = {"layout": layout, "solve": solve, "provenance": prov, "controller": ctl}.get(section, meta)
        value = holder.get(name or section)
        if value is not None:
            flat[key] = value
    if "cycle" not in flat:
        fail(src, "field 'meta_json' lacks key 'cycle'")
    cycle = parse_cycle(src, flat["cycle"], v3_label)
    doms = flat.get("domains")
    nodes = solve.get("nodes")
    if isinstance(doms, list):
        if nodes is not None and (not isinstance(nodes, list) or len(nodes) != len(doms)):
            fail(src, f"meta 'solve.nodes' must be a list of {len(doms)} node counts (one per domain), or null")
        flat["domains"] = [dict(d, nodes=nodes[v]) if isinstance(d, dict) and nodes is not None else d
                           for v, d in enumerate(doms)]
    flat["edges"] = edge_list(cycle)
    flat.update(other)
    return flat


def nest_v3(flat: Mapping[str, Any], controller: bool) -> dict[str, Any]:
    """The version-3 ``meta_json`` of a flat dict (:func:`flat_view`) of a gait with a
    ``controller`` or without; the inverse of :func:`flatten_v3`."""
    out: dict[str, Any] = {"layout": {}, "cycle": flat["cycle"], "mirror": flat["relabel"]}
    out["domains"] = [{k: d[k] for k in ("name", "stance", "actuated", "t0", "duration")} for d in flat["domains"]]
    out["step_period"], out["mean_speed"] = flat["step_period"], flat["mean_speed"]
    solve: dict[str, Any] = {}
    ctl: dict[str, Any] = {}
    prov: dict[str, Any] = {}
    for key, path in V3_PATHS.items():
        section, _, name = path.partition(".")
        target = {"layout": out["layout"], "solve": solve, "controller": ctl, "provenance": prov}.get(section)
        if target is not None and flat.get(key) is not None:
            target[name] = flat[key]
    nodes = [d.get("nodes") for d in flat["domains"]]
    if all(n is not None for n in nodes):
        solve["nodes"] = nodes
    out["solve"] = solve
    if controller:
        out["controller"] = ctl
    out["provenance"] = prov
    other = {k: v for k, v in flat.items() if k not in PART_KEYS}
    if other:
        out["other"] = other
    return out


def edge_list(cycle: GaitCycle) -> list[dict[str, Any]]:
    """The cycle's edges as the flat ``edges`` (domain indices, kind, feet, names)."""
    return [{"source": cycle.index(e.source), "target": cycle.index(e.target), "strike": list(e.strike),
             "lift": list(e.lift), "relabel": bool(e.relabel), "kind": "impact" if e.strike else "liftoff",
             "feet": list(e.strike) + list(e.lift), "source_name": e.source, "target_name": e.target}
            for e in cycle.edges]


# ------------------------------------------------------------------------- flat -> parts
def _controller(src: str, meta: dict[str, Any], extras: dict[str, np.ndarray],
                label: Label) -> StabilizedController | None:
    arrays = {k: extras[k] for k in CONTROLLER_EXTRAS if k in extras}
    if "law" not in meta and "stability" not in meta and not arrays:
        return None
    law = meta.get("law")
    if law is not None and not isinstance(law, str):
        fail(src, f"meta '{label('law')}' must be a string, got {json_kind(law)}")
    cert = meta.get("stability")
    if cert is not None and not isinstance(cert, dict):
        fail(src, f"meta '{label('stability')}' must be an object, got {json_kind(cert)}")
    orbit = None
    present = [k for k in ORBIT_ARRAYS if k in arrays]
    if "H0" in arrays or present:
        missing = [k for k in ("H0",) + ORBIT_ARRAYS if k not in arrays]
        if missing:
            have = [k for k in ("H0",) + ORBIT_ARRAYS if k in arrays]
            fail(src, f"field '{missing[0]}' is missing: the stabilized controller's outputs and its recorded "
                      f"orbit come together (has {', '.join(have)}, not {', '.join(missing)})")
        orbit = _part(src, label, RecordedOrbit, t=arrays["orbit_t"], q=arrays["orbit_q"],
                      dq=arrays["orbit_dq"], ddq=arrays["orbit_ddq"], domain=arrays["orbit_domain"],
                      u=arrays.get("orbit_u"))
    elif "orbit_u" in arrays:
        fail(src, "field 'orbit_u' without the recorded orbit (orbit_t, ...) it is sampled along")
    log = arrays.get("bmi_log_json")
    if log is not None and (log.shape != () or log.dtype.kind != "U"):
        fail(src, f"field 'bmi_log_json' must be a string scalar, got {log.dtype} {log.shape}")
    if law is not None and law not in ("io", "vc", "vc+ff", "pd"):
        fail(src, f"meta '{label('law')}' is {law[:40]!r}, expected one of io, vc, vc+ff, pd")
    return _part(src, label, StabilizedController, law=law, certificate=cert, H0=arrays.get("H0"), orbit=orbit,
                 bmi_log_json=None if log is None else str(log),
                 **{k: arrays.get(k) for k in CONTROLLER_ARRAYS if k != "H0"})


def _part(src: str, label: Label, cls: Any, **kw: Any) -> Any:
    """``cls(**kw)``, its one-line error put after the file's name."""
    try:
        return cls(**kw)
    except GaitFileError as exc:
        fail(src, str(exc))


def _solve(src: str, meta: dict[str, Any], label: Label) -> SolveInfo:
    sol = dict(meta["solver"])
    known = {"status", "success", "iterations", "wall_time", "cost", "stages", *SOLVER_TIMES}
    nodes = [d.get("nodes") for d in meta["domains"]]
    for key, value in (("iterations", sol.get("iterations")), ("wall_time", sol.get("wall_time"))):
        if value is not None:  # the checks of the part, named as the file names them
            try:
                parse_number(value, 0, integer=key == "iterations")
            except NumberError as exc:
                fail(src, f"meta '{label('solver')}.{key}' must be {exc.expected} or null, got {exc.got}")
    if not isinstance(sol["success"], bool):
        fail(src, f"meta '{label('solver')}.success' must be true or false, got {sol['success']!r:.40}")
    if not isinstance(sol["status"], str):
        fail(src, f"meta '{label('solver')}.status' must be a string, got {json_kind(sol['status'])}")
    stages = sol.get("stages", [])
    if not isinstance(stages, list) or not all(isinstance(s, dict) for s in stages):
        fail(src, f"meta '{label('solver')}.stages' must be a list of objects")
    for key in ("options", "solver_options", "summary"):
        if meta.get(key) is not None and not isinstance(meta[key], dict):
            fail(src, f"meta '{label(key)}' must be an object, got {json_kind(meta[key])}")
    return _part(src, label, SolveInfo, status=sol["status"], success=sol["success"], speed=meta["speed"],
                 mu=meta["mu"], transcription=meta["transcription"], iterations=sol.get("iterations"),
                 wall_time=sol.get("wall_time"), cost=sol.get("cost"),
                 times={k: sol[k] for k in SOLVER_TIMES if sol.get(k) is not None},
                 stages=tuple(stages), record={k: v for k, v in sol.items() if k not in known},
                 effort_limit=meta.get("effort_limit"),
                 nodes=tuple(nodes) if all(n is not None for n in nodes) else None,
                 options=meta.get("options"), options_digest=meta.get("options_digest"),
                 solver_options=meta.get("solver_options"), summary=meta.get("summary"))


def decode(src: str, meta: object, extras: Mapping[str, Any], *, robot: str, gait_name: str, t: np.ndarray,
           q: np.ndarray, u: np.ndarray, domain: np.ndarray, lam: np.ndarray, alpha: np.ndarray,
           label: Label = flat_label) -> dict[str, Any]:
    """The typed parts of a flat ``meta`` and the archive's other arrays ``extras``: keyword
    arguments of :class:`~quadhzd.io.gaitfile.Gait` (``durations``, ``layout``, ``cycle``,
    ``mirror``, ``solve``, ``controller``, ``provenance``, ``other``, ``extra_arrays``).  The sizes
    are the arrays' (``nq`` columns of ``q``, ``nu`` of ``u``, ``lam``'s feet, ``alpha``'s
    domains); ``step_period``, ``mean_speed``, ``created`` and ``quadhzd_version`` are filled in
    when missing, and for a format-1 file its cycle and foot frames."""
    from ..model.mirror import Mirror  # loads CasADi: import quadhzd.io stays cheap

    if not isinstance(meta, Mapping):
        fail(src, f"field 'meta_json' is a JSON {json_kind(meta)}, expected a JSON object")
    plain: dict[str, Any] = plain_json(src, "meta_json", dict(meta))
    span = float(t[-1] - t[0])
    plain.setdefault("step_period", span)
    if "mean_speed" not in plain:
        plain["mean_speed"] = float(q[-1, 0] - q[0, 0]) / span if span > 0 else 0.0
    plain.setdefault("created", now())
    plain.setdefault("quadhzd_version", __version__)
    nq, nu, n_feet, n_dom = q.shape[1], u.shape[1], lam.shape[1] // 3, alpha.shape[0]
    check_flat(src, plain, nq, nu, n_feet, n_dom, label)
    doms = plain["domains"]
    durations = [float(d["duration"]) for d in doms]
    check_grid(src, t, domain, durations, [float(d["t0"]) for d in doms],
               [(e["source"], e["target"]) for e in plain["edges"]],
               lambda v: f"meta '{label('domains')}[{v}]'")
    cycle = stored_cycle(src, plain, gait_name, label)
    if abs(plain["step_period"] - span) > 1e-9 * max(1.0, abs(float(t[-1]))):
        fail(src, f"meta '{label('step_period')}' {plain['step_period']:g} differs from t[-1] - t[0] = {span:g}")
    foot_frames = plain.get("foot_frames")
    if foot_frames is None:
        foot_frames = default_foot_frames(robot, plain["feet"])
    layout = _part(src, label, Layout, q_names=tuple(plain["q_names"]), actuated=tuple(plain["actuated"]),
                   feet=tuple(plain["feet"]), joint_groups=plain["joint_groups"],
                   joint_feet=None if plain.get("joint_feet") is None else tuple(plain["joint_feet"]),
                   foot_frames=foot_frames)
    arrays = {k: v for k, v in extras.items()}
    prov = {}
    for key in ("provenance", "library", "interpolated"):
        if plain.get(key) is not None and not isinstance(plain[key], dict):
            fail(src, f"meta '{label(key)}' must be an object, got {json_kind(plain[key])}")
        prov[key] = plain.get(key)
    return {
        "durations": tuple(durations), "layout": layout, "cycle": cycle,
        "mirror": Mirror.from_dict(plain["relabel"]), "solve": _solve(src, plain, label),
        "controller": _controller(src, plain, arrays, label),
        "provenance": _part(src, label, Provenance, created=plain["created"],
                            quadhzd_version=plain["quadhzd_version"], build=prov["provenance"],
                            library=prov["library"], interpolated=prov["interpolated"]),
        "other": {k: v for k, v in plain.items() if k not in PART_KEYS},
        "extra_arrays": {k: v for k, v in arrays.items() if k not in CONTROLLER_EXTRAS},
    }


# ------------------------------------------------------------------------- parts -> flat
def flat_view(g: Gait) -> dict[str, Any]:
    """The gait's parts in the flat layout of versions 1 and 2 (:attr:`Gait.meta`).  Its
    ``"stability"`` is the controller's certificate itself (not a copy)."""
    lay, sol, prov = g.layout, g.solve, g.provenance
    cyc = g.cycle.to_dict()
    starts = np.concatenate(([0], np.flatnonzero(np.diff(g.domain) != 0) + 1))
    domains = []
    for v, (d, dur) in enumerate(zip(cyc["domains"], g.durations)):
        entry = {**d, "t0": float(g.t[starts[v]]), "duration": float(dur)}
        if sol.nodes is not None:
            entry["nodes"] = sol.nodes[v]
        domains.append(entry)
    meta: dict[str, Any] = {"q_names": list(lay.q_names), "actuated": list(lay.actuated), "feet": list(lay.feet),
                            "joint_groups": {k: list(v) for k, v in lay.joint_groups.items()}}
    if lay.joint_feet is not None:
        meta["joint_feet"] = list(lay.joint_feet)
    meta.update(domains=domains, edges=edge_list(g.cycle), relabel=g.mirror.as_dict(), speed=sol.speed,
                mean_speed=g.mean_speed, step_period=g.step_period, mu=sol.mu, transcription=sol.transcription)
    if sol.effort_limit is not None:
        lim = sol.effort_limit
        meta["effort_limit"] = list(lim) if isinstance(lim, tuple) else lim
    for key in ("options", "options_digest", "solver_options"):
        if getattr(sol, key) is not None:
            meta[key] = getattr(sol, key)
    solver: dict[str, Any] = {"status": sol.status, "success": sol.success}
    for key in ("iterations", "wall_time", "cost"):
        if getattr(sol, key) is not None:
            solver[key] = getattr(sol, key)
    solver.update(sol.times)
    solver.update(sol.record)
    if sol.stages:
        solver["stages"] = [dict(s) for s in sol.stages]
    meta["solver"] = solver
    if sol.summary is not None:
        meta["summary"] = sol.summary
    meta["cycle"] = cyc
    if lay.foot_frames is not None:
        meta["foot_frames"] = dict(lay.foot_frames)
    for key, value in (("provenance", prov.build), ("library", prov.library), ("interpolated", prov.interpolated)):
        if value is not None:
            meta[key] = value
    meta["created"], meta["quadhzd_version"] = prov.created, prov.quadhzd_version
    c = g.controller
    if c is not None:
        if c.law is not None:
            meta["law"] = c.law
        if c.certificate is not None:
            meta["stability"] = c.certificate
    meta.update(g.other)
    return meta


def extras_view(g: Gait) -> dict[str, np.ndarray]:
    """Every array of the gait file besides the required ones (:attr:`Gait.extras`)."""
    out = dict(g.extra_arrays)
    if g.controller is not None:
        out.update(g.controller.arrays())
    return out


def archive_fields(g: Gait) -> dict[str, np.ndarray]:
    """The arrays of the gait's version-3 file, ``meta_json`` included."""
    meta = plain_json(g.source, "meta_json", nest_v3(flat_view(g), g.controller is not None))
    fields = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "robot": np.array(g.robot), "urdf_sha256": np.array(g.urdf_sha256),
        "gait": np.array(g.gait), "t": g.t, "q": g.q, "dq": g.dq, "ddq": g.ddq, "u": g.u,
        "domain": g.domain, "lam": g.lam, "alpha": g.alpha, "epsilon": np.array(g.epsilon, dtype=float),
        "meta_json": np.array(strict_dumps(meta)),  # key order kept
    }
    fields.update(extras_view(g))
    return fields


def check_controller(src: str, c: StabilizedController, n_dom: int, nu: int, nq: int) -> None:
    """The controller's arrays have the gait's sizes: ``H0`` (V, nu, nq), ``Gamma``
    (V, nu, 2 nq), the fixed points (2 nq), the orbit's states (N, nq), torques (N, nu) and
    domains 0..V-1."""
    for name, arr, shape in (("H0", c.H0, (n_dom, nu, nq)), ("Gamma", c.Gamma, (n_dom, nu, 2 * nq)),
                             ("x_star", c.x_star, (2 * nq,)), ("law_x_star", c.law_x_star, (2 * nq,))):
        if arr is not None and arr.shape != shape:
            fail(src, f"field '{name}' has shape {arr.shape}, expected {shape}")
    o = c.orbit
    if o is not None:
        if o.q.shape[1] != nq:
            fail(src, f"field 'orbit_q' has shape {o.q.shape}, expected ({o.t.size}, {nq})")
        if o.u is not None and o.u.shape[1] != nu:
            fail(src, f"field 'orbit_u' has shape {o.u.shape}, expected ({o.t.size}, {nu})")
        if o.domain.size and (o.domain.min() < 0 or o.domain.max() >= n_dom):
            fail(src, f"field 'orbit_domain' has indices outside 0..{n_dom - 1}")


def check_extra(src: str, name: str, value: object) -> np.ndarray:
    """An array of the file that no part holds: an identifier that names no required field or
    controller array, numeric (complex allowed), boolean or string, finite."""
    if not isinstance(name, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name) or name in REQUIRED_FIELDS:
        fail(src, f"extra field name '{name}' is not allowed (identifier, not a required field)")
    if name in CONTROLLER_EXTRAS:
        fail(src, f"extra field '{name}' is an array of the controller (Gait.controller), not an extra")
    arr = np.asarray(value)
    if arr.dtype.kind not in "biufcUS":
        fail(src, f"field '{name}' has dtype {arr.dtype} (object/structured arrays not allowed)")
    check_finite(src, name, arr)
    out = np.array(arr, copy=True)
    out.flags.writeable = False
    return out
