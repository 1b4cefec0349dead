"""Contact domains, edges, guards and gait cycles: immutable data (paper Section II),
validated on construction, with a plain-JSON form that round-trips."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import CycleError
from ..model.robot import LEGS

# a cycle's motor masks are per leg and joint kind (a quadruped with three motors per leg, the
# robot's actuated-joint order): the cycle is data, without a robot
JOINT_KINDS = ("hip_roll", "hip_pitch", "knee")
N_MOTORS = len(LEGS) * len(JOINT_KINDS)
_MIRROR = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}
_DIAGONAL = {"FL": "RR", "RR": "FL", "FR": "RL", "RL": "FR"}


def mirror_feet(feet):
    return tuple(sorted((_MIRROR[f] for f in feet), key=LEGS.index))


def _check_feet(feet, where):
    for f in feet:
        if f not in LEGS:
            raise ValueError(f"{where}: unknown foot '{f}' (expected one of {', '.join(LEGS)})")
    if len(set(feet)) != len(feet):
        raise ValueError(f"{where}: a foot is listed twice in {tuple(feet)}")
    return tuple(sorted(feet, key=LEGS.index))


def default_motors(stance):
    """The paper's actuation: which motors are OFF, as a set of (leg, joint-kind) pairs.

    Two feet: the rear standing leg's hip pitch is off.  Three feet: the hip pitches of the
    diagonal standing pair and the hip roll of the third standing leg are off.  Otherwise all on.
    """
    stance = tuple(stance)
    off = set()
    if len(stance) == 2:
        rear = [f for f in stance if f.startswith("R")]
        if len(rear) == 1:
            off.add((rear[0], "hip_pitch"))
        elif len(rear) == 2:  # both rear feet (a bound): the rear legs' hip pitch of the right one
            off.add(("RR", "hip_pitch"))
        else:  # both front feet
            off.add(("FR", "hip_pitch"))
    elif len(stance) == 3:
        pair = [f for f in stance if _DIAGONAL[f] in stance]
        third = [f for f in stance if f not in pair]
        off.update((f, "hip_pitch") for f in pair)
        off.update((f, "hip_roll") for f in third)
    return off


@dataclass(frozen=True)
class Domain:
    """A continuous domain: the stance feet and (optionally) the motor mask.

    ``motors`` is a tuple of 12 booleans in actuated-joint order (FL hip roll, FL hip pitch,
    FL knee, FR ..., RL ..., RR ...), ``None`` for the paper's default (:func:`default_motors`).
    """

    name: str
    stance: tuple
    motors: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "stance", _check_feet(tuple(self.stance), f"domain {self.name}: stance"))
        if self.motors is not None:
            if len(self.motors) != N_MOTORS:
                raise ValueError(f"domain {self.name}: motors must have {N_MOTORS} entries, got "
                                 f"{len(self.motors)}")
            object.__setattr__(self, "motors", tuple(bool(m) for m in self.motors))

    @property
    def swing(self):
        return tuple(f for f in LEGS if f not in self.stance)

    def motor_mask(self) -> np.ndarray:
        if self.motors is not None:
            return np.array(self.motors, dtype=bool)
        off = default_motors(self.stance)
        return np.array([(leg, k) not in off for leg in LEGS for k in JOINT_KINDS], dtype=bool)

    def mirrored(self, name=None):
        motors = None
        if self.motors is not None:
            m = np.array(self.motors).reshape(len(LEGS), len(JOINT_KINDS))
            m = m[[LEGS.index(_MIRROR[leg]) for leg in LEGS]]
            motors = tuple(m.ravel())
        return Domain(name or self.name + "'", mirror_feet(self.stance), motors)


@dataclass(frozen=True)
class Edge:
    """A transition: feet that lift (identity map) and feet that strike (plastic impact).

    ``relabel`` applies the left/right relabeling after the map (the end of a half cycle); the
    physical target is then the mirror of ``target``.  The guard is the striking foot's height
    reaching 0 moving down, or, for a pure lift-off, the lifting foot's normal force reaching 0.
    """

    source: str
    target: str
    strike: tuple = ()
    lift: tuple = ()
    relabel: bool = False

    def __post_init__(self):
        where = f"edge {self.source}->{self.target}"
        object.__setattr__(self, "strike", _check_feet(tuple(self.strike), f"{where}: strike"))
        object.__setattr__(self, "lift", _check_feet(tuple(self.lift), f"{where}: lift"))

    @property
    def kind(self):
        if self.strike and self.lift:
            return "impact+liftoff"
        return "impact" if self.strike else "liftoff"


@dataclass(frozen=True)
class Guard:
    """The guard that ends a domain: one definition for the NLP, the simulator and the Poincare
    map (each evaluates it with its own numerics).

    * ``"strike"``: the height of ``foot`` (the first striking foot of the edge) reaches 0
      moving down.  The NLP makes it transversal: the foot moves down at least
      ``ProblemOptions.strike_speed`` at the designed touchdown.
    * ``"liftoff"``: the normal force of ``foot`` (the lifting foot of a pure lift-off edge)
      reaches 0 moving down (the paper's N_lift = 0).  The NLP makes it transversal:
      dN/dt <= -``ProblemOptions.liftoff_rate`` m g at the designed lift-off.

    Neither is searched before ``min_time_frac`` of the designed duration (a foot that has just
    lifted starts at height 0; a foot that has just struck starts at force 0).  An edge that
    strikes and lifts at once (walk, amble) is a strike guard: the lifting foot leaves at the
    impact.
    """

    kind: str
    foot: str
    min_time_frac: float = 0.05


def edge_guard(edge) -> Guard:
    """The :class:`Guard` of ``edge``."""
    if edge.strike:
        return Guard("strike", edge.strike[0])
    if edge.lift:
        return Guard("liftoff", edge.lift[0])
    raise ValueError(f"edge {edge.source}->{edge.target}: neither strikes nor lifts a foot, so it "
                     "has no guard")


@dataclass(frozen=True)
class GaitCycle:
    """A directed cycle of domains joined by edges (checked on construction)."""

    name: str
    domains: tuple
    edges: tuple
    allow_flight: bool = False
    _index: dict[str, int] = field(default_factory=dict, repr=False, compare=False)  # set in __post_init__

    def __post_init__(self):
        object.__setattr__(self, "domains", tuple(self.domains))
        object.__setattr__(self, "edges", tuple(self.edges))
        object.__setattr__(self, "_index", {d.name: i for i, d in enumerate(self.domains)})
        _validate_cycle(self)

    def domain(self, name: str) -> Domain:
        return self.domains[self._index[name]]

    def index(self, name: str) -> int:
        return self._index[name]

    def edge_from(self, name: str) -> Edge:
        return next(e for e in self.edges if e.source == name)

    def physical_target(self, edge: Edge) -> Domain:
        target = self.domain(edge.target)
        return target.mirrored() if edge.relabel else target

    @property
    def relabels(self) -> bool:
        return any(e.relabel for e in self.edges)

    def to_dict(self) -> dict[str, Any]:
        """The cycle as plain JSON data; :meth:`from_dict` gives back an equal cycle.

        ``{"name", "allow_flight", "domains": [{"name", "stance", "motors", "actuated"}],
        "edges": [{"source", "target", "strike", "lift", "relabel", "kind", "feet"}]}``.
        ``motors`` is the domain's field (``None``: the paper's default, :func:`default_motors`;
        else 12 booleans); ``actuated`` the motor mask in effect (12 booleans, actuated-joint
        order), so a reader without quadhzd needs no rule.  ``kind`` (``impact``, ``liftoff``,
        ``impact+liftoff``) and ``feet`` (strike then lift) are derived, for readers too.
        """
        return {
            "name": self.name,
            "allow_flight": bool(self.allow_flight),
            "domains": [{"name": d.name, "stance": list(d.stance),
                         "motors": None if d.motors is None else list(d.motors),
                         "actuated": d.motor_mask().tolist()} for d in self.domains],
            "edges": [{"source": e.source, "target": e.target, "strike": list(e.strike),
                       "lift": list(e.lift), "relabel": bool(e.relabel), "kind": e.kind,
                       "feet": list(e.strike) + list(e.lift)} for e in self.edges],
        }

    # the historical name (fills a gait file's meta "domains"/"edges"): the same dict
    as_dict = to_dict

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> GaitCycle:
        """The cycle of a :meth:`to_dict` dict (or one written by hand), validated.

        Required: ``name``, ``domains`` (each ``name``, ``stance``), ``edges`` (each ``source``,
        ``target``; ``strike``, ``lift`` default to none, ``relabel`` to false).  Optional:
        ``allow_flight`` (false); per domain ``motors`` (null or 12 booleans) and/or
        ``actuated`` (12 booleans: with no ``motors``, the default mask if equal to it, else
        explicit); per edge ``kind`` and ``feet``, checked against strike/lift.  Unknown keys are
        errors.  Raises :class:`quadhzd.errors.CycleError` (a ``ValueError``) naming the field.
        """
        return _cycle_from_dict(d)

    def describe(self) -> list[str]:
        """Readable lines: domains (stance, motors off) and edges (``quadhzd cycle show``)."""
        half = " (half cycle: the last edge relabels left/right)" if self.relabels else ""
        lines = [f"cycle {self.name}: {len(self.domains)} domain{'s' * (len(self.domains) != 1)}"
                 f"{half}{', flight allowed' if self.allow_flight else ''}"]
        width = max(len(d.name) for d in self.domains)
        kinds = JOINT_KINDS
        for d in self.domains:
            off = [f"{leg} {k}" for i, (leg, k) in enumerate((leg, k) for leg in LEGS for k in kinds)
                   if not d.motor_mask()[i]]
            lines.append(f"  domain {d.name:<{width}}  stance {'+'.join(d.stance) or 'none':<12} "
                         f"motors off: {', '.join(off) or 'none'}"
                         f"{'' if d.motors is None else ' (explicit mask)'}")
        for e in self.edges:
            parts = ([f"strike {'+'.join(e.strike)}"] if e.strike else []) + \
                    ([f"lift {'+'.join(e.lift)}"] if e.lift else [])
            lines.append(f"  edge   {e.source} -> {e.target}: {e.kind} {', '.join(parts) or '(no contact change)'}"
                         f"{', relabel' if e.relabel else ''}")
        return lines


MAX_DOMAINS = 64  # domains of one cycle (the built-in ones have 1 to 4; an NLP grows with them)
MAX_NAME = 100  # characters of a cycle's or a domain's name (it goes into file names)
_CYCLE_KEYS = {"name", "allow_flight", "domains", "edges"}
_DOMAIN_KEYS = {"name", "stance", "motors", "actuated"}
_EDGE_KEYS = {"source", "target", "strike", "lift", "relabel", "kind", "feet"}


def _cycle_from_dict(d) -> GaitCycle:
    def fail(where, msg):
        raise CycleError(f"cycle{label}: {where}: {msg}" if where else f"cycle{label}: {msg}")

    label = ""
    if not isinstance(d, Mapping):
        fail("", f"expected a JSON object, got {type(d).__name__}")
    name = d.get("name")
    if isinstance(name, str) and name:
        label = f" '{name}'"
    unknown = sorted(set(d) - _CYCLE_KEYS)
    if unknown:
        fail(f"key '{unknown[0]}'", f"unknown (expected {', '.join(sorted(_CYCLE_KEYS))})")
    for key in ("name", "domains", "edges"):
        if key not in d:
            fail(f"'{key}'", "missing")
    if not isinstance(name, str) or not name.strip():
        fail("'name'", f"must be a non-empty string, got {name!r}")
    if len(name) > MAX_NAME:
        label = f" '{name[:24]}...'"
        fail("'name'", f"is {len(name)} characters long; at most {MAX_NAME}")
    flight = d.get("allow_flight", False)
    if not isinstance(flight, bool):
        fail("'allow_flight'", f"must be true or false, got {flight!r}")

    def feet(value, where):
        if not isinstance(value, (list, tuple)) or not all(isinstance(f, str) for f in value):
            fail(f"'{where}'", f"must be a list of foot names ({', '.join(LEGS)}), got {value!r}")
        try:
            return _check_feet(tuple(value), "")
        except ValueError as exc:
            fail(f"'{where}'", str(exc).lstrip(": "))

    def mask(value, where):
        if not isinstance(value, (list, tuple)) or len(value) != N_MOTORS or not all(
                isinstance(m, bool) for m in value):
            fail(f"'{where}'", f"must be a list of {N_MOTORS} booleans (actuated-joint order), got {value!r}")
        return tuple(value)

    def entry(obj, where, allowed, required):  # an object with known keys, the required there
        if not isinstance(obj, Mapping):
            fail(f"'{where}'", "must be an object")
        unknown = sorted(set(obj) - allowed)
        if unknown:
            fail(f"'{where}.{unknown[0]}'", f"unknown key (expected {', '.join(sorted(allowed))})")
        for key in required:
            if key not in obj:
                fail(f"'{where}.{key}'", "missing")

    for key in ("domains", "edges"):
        if not isinstance(d[key], (list, tuple)) or not d[key]:
            fail(f"'{key}'", "must be a non-empty list")
        if len(d[key]) > MAX_DOMAINS:
            fail(f"'{key}'", f"{len(d[key])} {key}; a cycle has at most {MAX_DOMAINS} domains (and one edge out "
                             "of each)")
    domains = []
    for i, dd in enumerate(d["domains"]):
        where = f"domains[{i}]"
        entry(dd, where, _DOMAIN_KEYS, ("name", "stance"))
        if not isinstance(dd["name"], str) or not dd["name"]:
            fail(f"'{where}.name'", f"must be a non-empty string, got {dd['name']!r}")
        if len(dd["name"]) > MAX_NAME:
            fail(f"'{where}.name'", f"is {len(dd['name'])} characters long; at most {MAX_NAME}")
        stance = feet(dd["stance"], f"{where}.stance")
        motors = dd.get("motors")
        if motors is not None:
            motors = mask(motors, f"{where}.motors")
        dom = Domain(dd["name"], stance, motors)
        if "actuated" in dd:
            act = mask(dd["actuated"], f"{where}.actuated")
            if "motors" not in dd:  # a mask only: the default when it is the default
                default = Domain(dd["name"], stance)
                dom = default if tuple(default.motor_mask()) == act else Domain(dd["name"], stance, act)
            elif tuple(dom.motor_mask()) != act:
                fail(f"'{where}.actuated'", "disagrees with its 'motors' "
                     + ("(null: the default mask of this stance)" if motors is None else ""))
        domains.append(dom)
    edges = []
    for i, ed in enumerate(d["edges"]):
        where = f"edges[{i}]"
        entry(ed, where, _EDGE_KEYS, ("source", "target"))
        for key in ("source", "target"):
            if not isinstance(ed[key], str):
                fail(f"'{where}.{key}'", f"must be a domain name, got {ed[key]!r}")
        strike = feet(ed.get("strike", []), f"{where}.strike")
        lift = feet(ed.get("lift", []), f"{where}.lift")
        relabel = ed.get("relabel", False)
        if not isinstance(relabel, bool):
            fail(f"'{where}.relabel'", f"must be true or false, got {relabel!r}")
        edge = Edge(ed["source"], ed["target"], strike, lift, relabel)
        if "kind" in ed and ed["kind"] != edge.kind:
            fail(f"'{where}.kind'", f"is {ed['kind']!r} but the edge is {edge.kind!r} "
                 f"(strike {list(strike)}, lift {list(lift)})")
        if "feet" in ed and (not isinstance(ed["feet"], (list, tuple))
                             or list(ed["feet"]) != list(strike) + list(lift)):
            fail(f"'{where}.feet'", f"is {ed['feet']!r}, expected strike then lift "
                 f"{list(strike) + list(lift)}")
        edges.append(edge)
    try:
        return GaitCycle(name, tuple(domains), tuple(edges), flight)
    except ValueError as exc:  # the structure: one closed cycle, contact bookkeeping
        raise CycleError(str(exc)) from None


def _validate_cycle(cycle: GaitCycle):
    names = [d.name for d in cycle.domains]
    if not names:
        raise ValueError(f"cycle {cycle.name}: has no domains")
    if len(names) > MAX_DOMAINS or len(cycle.edges) > MAX_DOMAINS:
        raise ValueError(f"cycle {str(cycle.name)[:40]}: {len(names)} domains and {len(cycle.edges)} edges; "
                         f"at most {MAX_DOMAINS} domains")
    if len(set(names)) != len(names):
        raise ValueError(f"cycle {cycle.name}: duplicate domain names {names}")
    if not cycle.allow_flight:
        for d in cycle.domains:
            if not d.stance:
                raise ValueError(f"cycle {cycle.name}: domain {d.name} has no stance feet "
                                 "(this gait needs support; pass allow_flight=True for flight phases)")
    index = {n: i for i, n in enumerate(names)}
    out = {}
    for e in cycle.edges:
        for end in (e.source, e.target):
            if end not in index:
                raise ValueError(f"cycle {cycle.name}: edge {e.source}->{e.target} names unknown domain {end}")
        if e.source in out:
            raise ValueError(f"cycle {cycle.name}: domain {e.source} has two outgoing edges")
        out[e.source] = e
    for n in names:
        if n not in out:
            raise ValueError(f"cycle {cycle.name}: domain {n} has no outgoing edge")
    # one closed cycle through every domain
    seen, cur = [], names[0]
    while cur not in seen:
        seen.append(cur)
        cur = out[cur].target
    if cur != names[0] or len(seen) != len(names):
        missing = [n for n in names if n not in seen]
        raise ValueError(f"cycle {cycle.name}: not one closed cycle (domain {missing[0] if missing else cur} "
                         "is not on the cycle through " + names[0] + ")")
    # contact bookkeeping of every edge
    for e in cycle.edges:
        src = cycle.domain(e.source)
        tgt = cycle.domain(e.target)
        phys = tgt.mirrored() if e.relabel else tgt
        for f in e.lift:
            if f not in src.stance:
                raise ValueError(f"cycle {cycle.name}: edge {e.source}->{e.target} lifts {f}, "
                                 f"which is not a stance foot of {e.source}")
        for f in e.strike:
            if f in src.stance:
                raise ValueError(f"cycle {cycle.name}: edge {e.source}->{e.target} strikes {f}, "
                                 f"which already stands in {e.source}")
        after = tuple(sorted(set(src.stance) - set(e.lift) | set(e.strike), key=LEGS.index))
        if after != phys.stance:
            raise ValueError(f"cycle {cycle.name}: edge {e.source}->{e.target} leaves feet {after} on the "
                             f"ground, but {'the mirror of ' if e.relabel else ''}{e.target} stands on "
                             f"{tgt.stance}")


def mirror_cycle(cycle) -> GaitCycle:
    """The same cycle with left and right exchanged (domains keep their names)."""
    domains = tuple(d.mirrored(d.name) for d in cycle.domains)
    edges = tuple(Edge(e.source, e.target, mirror_feet(e.strike), mirror_feet(e.lift), e.relabel)
                  for e in cycle.edges)
    return GaitCycle(cycle.name + "_mirrored", domains, edges, cycle.allow_flight)

