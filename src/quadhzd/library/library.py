"""A built gait library: its entries, and gaits between them.

:meth:`Library.gait_at` blends the two entries around a speed, as gait-library controllers do on
hardware: the Bezier coefficients and the domain durations, linearly in the speed.  The blended
gait also carries the blended trajectories (states in normalized time ``tau = (t - t0)/T``, so
``dq`` and ``ddq`` are blended as ``dq T`` and ``ddq T^2`` and then divided by the blended
duration; torques and contact forces as they are), so the Pinocchio re-check
(:func:`quadhzd.opt.verify.check_gait`) can say how far it is from a feasible gait:
:meth:`Library.feasibility` compares its residuals with those of a direct solve at that speed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import opt  # opt.optimize looked up at each call: a caller (or a test) may replace it
from ..errors import OptionsError, QuadhzdError
from ..io.gaitfile import Gait, contact_summary
from ..io.parts import Provenance
from ..model.robot import load_robot
from ..opt import ProblemOptions, SolverOptions
from ..opt.verify import check_gait
from .index import COLUMNS, Index, cost_of_transport, integral_u2, speed_key, speed_label


def _float(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


@dataclass
class FeasibilityReport:
    """How far :meth:`Library.gait_at`'s blend is from feasible, against a direct solve."""

    gait: str
    speed: float
    neighbours: list  # the two entry speeds blended
    weight: float  # of the upper neighbour
    interpolated: dict  # check_gait residuals of the blend
    direct: dict | None  # check_gait residuals of the direct solve (None: not solved)
    direct_success: bool | None = None
    direct_time: float | None = None
    cost: dict = field(default_factory=dict)  # integral |u|^2 of blend / direct
    cost_of_transport: dict = field(default_factory=dict)
    mean_speed: dict = field(default_factory=dict)
    durations: dict = field(default_factory=dict)

    @property
    def worst(self):
        """(residual name, value) of the largest residual of the blend."""
        k = max(self.interpolated, key=self.interpolated.get)
        return k, self.interpolated[k]

    def as_dict(self):
        return {"gait": self.gait, "speed": self.speed, "neighbours": self.neighbours,
                "weight": self.weight, "residuals": {"interpolated": self.interpolated,
                                                     "direct": self.direct},
                "direct_success": self.direct_success, "direct_time": self.direct_time,
                "cost": self.cost, "cost_of_transport": self.cost_of_transport,
                "mean_speed": self.mean_speed, "durations": self.durations}

    def lines(self):
        lo, hi = self.neighbours
        out = [f"interpolated {self.gait} at {self.speed:g} m/s: {1 - self.weight:.3f} x "
               f"{speed_label(lo)} m/s + {self.weight:.3f} x {speed_label(hi)} m/s",
               f"{'residual':<16} {'interpolated':>13} {'direct solve':>13}"]
        for k, v in self.interpolated.items():
            d = "-" if self.direct is None else f"{self.direct.get(k, float('nan')):.3e}"
            out.append(f"{k:<16} {v:>13.3e} {d:>13}")
        for name, vals in (("cost", self.cost), ("cost of transport", self.cost_of_transport),
                           ("mean speed", self.mean_speed)):
            d = vals.get("direct")
            out.append(f"{name:<16} {vals['interpolated']:>13.4g} {'-' if d is None else format(d, '.4g'):>13}")
        if self.direct_time is not None:
            out.append(f"direct solve     {'ok' if self.direct_success else 'FAILED'} in {self.direct_time:.1f} s")
        return out


class Library:
    """A library folder (``index.csv`` and the gait files; see :mod:`quadhzd.library.index`)."""

    def __init__(self, directory):
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise QuadhzdError(f"{self.directory}: no such library folder")
        self.index = Index.load(self.directory, missing_ok=False)

    @property
    def rows(self) -> list:
        return self.index.sorted_rows()

    def entries(self, gait=None, robot=None, status="ok") -> list:
        """Rows (sorted by speed) of ``gait`` on ``robot`` with ``status`` (None: any)."""
        return sorted((r for r in self.rows if (gait is None or r["gait"] == gait)
                       and (robot is None or r["robot"] == robot)
                       and (status is None or r["status"] == status)), key=lambda r: r["speed"])

    def load(self, row):
        return Gait.load(self.index.file(row))

    def summary(self) -> dict:
        """Per robot and gait: entries, failures, speed range, the cheapest speed, times."""
        groups: dict[tuple[str, str], list[dict]] = {}
        for r in self.rows:
            g = groups.setdefault((r["robot"], r["gait"]), [])
            g.append(r)
        out = []
        for (robot, gait), rows in sorted(groups.items()):
            ok = [r for r in rows if r["status"] == "ok"]
            cot = [r for r in ok if r["cost_of_transport"] is not None]
            best = min(cot, key=lambda r: r["cost_of_transport"]) if cot else None
            times = sorted(r["solve_time"] for r in ok if r["solve_time"] is not None)
            out.append({
                "robot": robot, "gait": gait, "entries": len(rows), "ok": len(ok),
                "failed": len(rows) - len(ok),
                "speeds": [min(r["speed"] for r in rows), max(r["speed"] for r in rows)],
                "cheapest": None if best is None else {"speed": best["speed"],
                                                       "cost_of_transport": best["cost_of_transport"]},
                "median_solve_time": times[len(times) // 2] if times else None,
                "stabilized": sum(r["rho"] is not None for r in rows),
                "options_digests": sorted({r["options_digest"] for r in rows}),
                "failures": [{"speed": r["speed"], "reason": r["reason"]} for r in rows if r["status"] != "ok"],
            })
        cheapest: dict[float, tuple[str, float]] = {}  # speed -> the gait of lowest cost of transport
        for r in self.rows:
            if r["status"] == "ok" and r["cost_of_transport"] is not None:
                s = speed_key(r["speed"])
                if s not in cheapest or r["cost_of_transport"] < cheapest[s][1]:
                    cheapest[s] = (r["gait"], r["cost_of_transport"])
        return {"directory": str(self.directory), "entries": len(self.rows),
                "ok": sum(r["status"] == "ok" for r in self.rows), "columns": list(COLUMNS),
                "gaits": out,
                "cheapest_gait": [{"speed": s, "gait": g, "cost_of_transport": c}
                                  for s, (g, c) in sorted(cheapest.items())]}

    def lines(self):
        d = self.summary()
        out = [f"library      {d['directory']}: {d['entries']} entries, {d['ok']} ok"]
        for g in d["gaits"]:
            best = g["cheapest"]
            med = g["median_solve_time"]
            out.append(f"  {g['robot']} {g['gait']:<8} {g['ok']}/{g['entries']} ok, "
                       f"{g['speeds'][0]:g}-{g['speeds'][1]:g} m/s"
                       + ("" if best is None else f", lowest cost of transport {best['cost_of_transport']:.3f}"
                          f" at {best['speed']:g} m/s")
                       + ("" if med is None else f", median solve {med:.2f} s")
                       + (f", {g['stabilized']} stabilized" if g["stabilized"] else ""))
            for f in g["failures"]:
                out.append(f"    failed {f['speed']:g} m/s: {f['reason']}")
        if d["cheapest_gait"]:
            out.append("cheapest     " + ", ".join(f"{c['speed']:g} {c['gait']}" for c in d["cheapest_gait"]))
        return out

    # ------------------------------------------------------------------ interpolation
    def _robot_of(self, gait, robot):
        robots = sorted({r["robot"] for r in self.entries(gait)})
        if not robots:
            raise OptionsError("gait", f"gait: no solved {gait} entries in {self.directory}")
        if robot is None:
            if len(robots) > 1:
                raise OptionsError("robot", f"robot: the library has {gait} entries of "
                                            f"{', '.join(robots)}; name one")
            return robots[0]
        if robot not in robots:
            raise OptionsError("robot", f"robot: no solved {gait} entries of {robot} (has {', '.join(robots)})")
        return robot

    def neighbours(self, gait, speed, robot=None):
        """(lower row, upper row, weight of the upper) of the solved entries around ``speed``."""
        robot = self._robot_of(gait, robot)
        rows = self.entries(gait, robot)
        digests = {r["options_digest"] for r in rows}
        if len(digests) > 1:  # blend only entries of one problem
            raise QuadhzdError(f"{self.directory}: {gait} entries of {len(digests)} option sets; "
                               "interpolation needs one")
        s = float(speed)
        lo_s, hi_s = rows[0]["speed"], rows[-1]["speed"]
        if not (lo_s - 1e-9 <= s <= hi_s + 1e-9):
            raise OptionsError("speed", f"speed: {s:g} m/s is outside the {gait} entries' "
                                        f"{lo_s:g}-{hi_s:g} m/s")
        for r in rows:
            if abs(r["speed"] - s) <= 1e-9:
                return r, r, 0.0
        lo = max((r for r in rows if r["speed"] < s), key=lambda r: r["speed"])
        hi = min((r for r in rows if r["speed"] > s), key=lambda r: r["speed"])
        return lo, hi, (s - lo["speed"]) / (hi["speed"] - lo["speed"])

    def gait_at(self, gait, speed, robot=None):
        """The gait at ``speed`` blended from the two solved entries around it (an entry itself
        when ``speed`` is one): Bezier coefficients ``alpha`` and durations linear in the
        speed.  Its ``solve.status`` is ``"interpolated"`` (not a solve) and its
        ``provenance.interpolated`` names the entries and the weight."""
        lo, hi, w = self.neighbours(gait, speed, robot)
        a = self.load(lo)
        if lo is hi:
            return a
        b = self.load(hi)
        return blend(a, b, w, float(speed), sources=[lo["file"], hi["file"]])

    def feasibility(self, gait, speed, robot=None, direct=True, solver=None) -> FeasibilityReport:
        """Pinocchio re-check residuals of :meth:`gait_at` and, with ``direct``, of a direct
        solve at ``speed`` (the library's problem, warm started from the nearer neighbour)."""
        lo, hi, w = self.neighbours(gait, speed, robot)
        g = self.gait_at(gait, speed, robot)
        robot_obj = load_robot(lo["robot"])
        if robot_obj.urdf_sha256 != lo["urdf_sha256"]:
            raise QuadhzdError(f"{self.directory}: the entries were solved on another {lo['robot']} URDF")
        rep = FeasibilityReport(gait, float(speed), [lo["speed"], hi["speed"]], w,
                                {k: float(v) for k, v in check_gait(robot_obj, g).items()}, None)
        rep.cost = {"interpolated": integral_u2(g)}
        rep.cost_of_transport = {"interpolated": _float(cost_of_transport(g, robot_obj.mass))}
        rep.mean_speed = {"interpolated": g.mean_speed}
        rep.durations = {"interpolated": list(g.durations)}
        if direct:
            near = self.load(lo if w <= 0.5 else hi)
            options = replace(ProblemOptions.from_dict(near.solve.options or {}), speed=float(speed))
            t0 = time.perf_counter()
            res = opt.optimize(robot_obj, gait, options, solver or SolverOptions(), warm=near)
            rep.direct_time = time.perf_counter() - t0
            rep.direct_success = bool(res.success)
            d = res.gait
            rep.direct = {k: float(v) for k, v in check_gait(robot_obj, d).items()}
            rep.cost["direct"] = integral_u2(d)
            rep.cost_of_transport["direct"] = _float(cost_of_transport(d, robot_obj.mass))
            rep.mean_speed["direct"] = d.mean_speed
            rep.durations["direct"] = list(d.durations)
        return rep


def blend(a, b, w, speed, sources=None):
    """``(1 - w) a + w b`` of two gaits of one problem (same cycle, nodes, degree): alpha and
    durations, and the trajectories in normalized time (see the module doc)."""
    if a.q.shape != b.q.shape or a.alpha.shape != b.alpha.shape or not np.array_equal(a.domain, b.domain):
        raise QuadhzdError("interpolation: the two entries have different grids (nodes or degree)")
    if a.cycle.to_dict() != b.cycle.to_dict():
        raise QuadhzdError("interpolation: the two entries have different cycles")
    mix = lambda x, y: (1.0 - w) * x + w * y  # noqa: E731
    n = len(a.cycle.domains)
    ta, tb = np.array(a.durations), np.array(b.durations)
    T = mix(ta, tb)
    t = np.empty_like(a.t)
    dq, ddq = np.empty_like(a.dq), np.empty_like(a.ddq)
    t0 = a.t[0]
    for v in range(n):
        rows = a.domain == v
        tau = (a.t[rows] - a.t[rows][0]) / ta[v]
        t[rows] = t0 + tau * T[v]
        dq[rows] = mix(a.dq[rows] * ta[v], b.dq[rows] * tb[v]) / T[v]
        ddq[rows] = mix(a.ddq[rows] * ta[v] ** 2, b.ddq[rows] * tb[v] ** 2) / T[v] ** 2
        t0 += T[v]
    q, u, lam = mix(a.q, b.q), mix(a.u, b.u), mix(a.lam, b.lam)
    min_normal, max_ratio = contact_summary(lam, a.stance())
    groups = a.layout.joint_groups
    solve = replace(a.solve, speed=float(speed), status="interpolated", success=False, iterations=0, wall_time=0.0,
                    cost=None, times={}, stages=(), record={},
                    summary={"max_abs_u": {g: float(np.abs(u[:, list(idx)]).max()) for g, idx in groups.items()},
                             "min_normal_force": min_normal, "max_friction_ratio": max_ratio})
    provenance = Provenance(build=a.provenance.build, interpolated={
        "sources": sources or [], "speeds": [a.solve.speed, b.solve.speed], "weight": float(w)})
    return Gait(robot=a.robot, gait=a.gait, urdf_sha256=a.urdf_sha256, t=t, q=q, dq=dq, ddq=ddq, u=u,
                domain=a.domain, lam=lam, alpha=mix(a.alpha, b.alpha), epsilon=mix(a.epsilon, b.epsilon),
                durations=tuple(float(x) for x in T), layout=a.layout, cycle=a.cycle, mirror=a.mirror, solve=solve,
                provenance=provenance, other=a.other)  # a blend certifies no controller
