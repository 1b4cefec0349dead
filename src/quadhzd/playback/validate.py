"""The stabilizer looks at physics before it writes: the input gait and the stabilized result
played side by side in MuJoCo under the law the result certifies (``stabilize --validate``).

* ``quick``: the fixed set :data:`QUICK_SCENARIOS` (:func:`quadhzd.playback.margins.parse_scenarios`
  names), :data:`QUICK_SECONDS` per run; the measure is the number of scenarios survived.
* ``margins``: the full bisection of :func:`quadhzd.playback.margins.find_margins` for both
  files; the measure is per family, and the result is *worse* when it is below the input in
  more families than it is above.
* ``none``: nothing is measured, and nothing about physics is claimed.

The outcome (:class:`PhysicsCheck`) is stored in the stabilized gait's certificate
(``Gait.controller.certificate["physics"]``) and printed; a result that measures worse than its
input is not written as stabilized unless the caller allows it.  The stabilizer (a lower layer) takes the
check as a function: ``stabilize(gait, physics=physics_for("quick"))``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

from ..errors import OptionsError
from .margins import find_margins, kept_walking, parse_scenarios
from .robustness import run_suite
from .scene import CONTROL_RATE, PHYSICS_TIMESTEP

MODES = ("quick", "margins", "none")
QUICK_SCENARIOS = ("nominal", "push_forward=10", "push_lateral=10", "step_up=0.02",
                   "step_down=0.02", "friction=0.4", "noise=0.005")
QUICK_SECONDS = 10.0


def mujoco_available():
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def default_mode():
    """``quick`` when MuJoCo imports, else ``none``."""
    return "quick" if mujoco_available() else "none"


def check_mode(mode, option="validate"):
    if mode not in MODES:
        raise OptionsError(option, f"{option}: expected one of {', '.join(MODES)}, got {mode!r}")
    if mode != "none" and not mujoco_available():
        raise OptionsError(option, f"{option} {mode}: MuJoCo is not installed "
                                   "(pip install quadhzd[mujoco]); use 'none'")
    return mode


def require_mujoco(option):
    """An :class:`OptionsError` naming ``option`` unless MuJoCo imports."""
    if not mujoco_available():
        raise OptionsError(option, f"{option}: MuJoCo is not installed (pip install quadhzd[mujoco])")


@dataclass
class PhysicsCheck:
    """Input and result measured in MuJoCo under ``law``: ``before``/``after`` are, for
    ``quick``, ``{scenario: survived}``; for ``margins``, ``{family: value or None}``.
    ``worse``: the result measured below the input (see the module docstring)."""

    mode: str
    law: str
    seconds: float
    before: dict = field(default_factory=dict)
    after: dict = field(default_factory=dict)
    worse: bool = False
    wall: float = 0.0
    detail: dict = field(default_factory=dict)
    law_before: str = ""  # the input's law, when it is not ``law``
    timestep: float = PHYSICS_TIMESTEP  # MuJoCo's physics step [s] of the runs
    rate: float = CONTROL_RATE  # the controllers' rate [Hz]

    def score(self):
        """(input, result) as printed: scenarios survived, or families better/worse."""
        if self.mode == "quick":
            return sum(self.before.values()), sum(self.after.values())
        up = sum(_better(f, self.after[f], self.before[f]) for f in self.after)
        down = sum(_better(f, self.before[f], self.after[f]) for f in self.after)
        return down, up

    def lines(self):
        if self.mode == "none":
            return ["[physics] not measured (--validate none): no robustness is claimed"]
        out = []
        if self.mode == "quick":
            a, b = self.score()
            n = len(self.before)
            was = (f" (input under {self.law_before})" if self.law_before not in ("", self.law)
                   else "")
            out.append(f"[physics] MuJoCo, law {self.law}{was}, {self.seconds:g} s runs: input "
                       f"survives {a} of {n} scenarios, result {b} of {n} ({self.wall:.0f} s)")
            lost = [s for s in self.before if self.before[s] and not self.after[s]]
            gained = [s for s in self.before if self.after[s] and not self.before[s]]
            if lost:
                out.append("[physics] the result falls in: " + ", ".join(lost))
            if gained:
                out.append("[physics] the result survives beyond the input: " + ", ".join(gained))
        else:
            out.append(f"[physics] MuJoCo margins, law {self.law}, {self.seconds:g} s runs "
                       f"({self.wall:.0f} s): family: input -> result")
            for f in self.before:
                out.append(f"[physics]   {f}: {_txt(self.before[f])} -> {_txt(self.after[f])}")
        out.append("[physics] the result measures WORSE than its input" if self.worse
                   else "[physics] the result measures at least as robust as its input")
        return out

    def as_dict(self):
        return {"mode": self.mode, "law": self.law, "law_before": self.law_before or self.law,
                "seconds": float(self.seconds),
                "before": dict(self.before), "after": dict(self.after), "worse": bool(self.worse),
                "wall": float(self.wall), "detail": self.detail,
                "physics_timestep": float(self.timestep), "control_rate": float(self.rate)}


def _txt(v):
    return "fails undisturbed" if v is None else f"{v:.4g}"


def _better(family, a, b):
    """a is a strictly larger margin than b (friction: lower mu)."""
    if a is None:
        return False
    if b is None:
        return True
    return a < b if family == "friction" else a > b


def physics_check(before, after, robot, *, mode="quick", law="io", law_before=None,
                  seconds=None, workers=1, log=None, reuse=None):
    """Play ``before`` (the input) and ``after`` (the stabilized gait) in MuJoCo, the result
    under ``law`` and the input under ``law_before`` (default the same: the io stabilizer
    changes the controller of one law; a certification of another law compares the law the
    input ran until now); a :class:`PhysicsCheck` (``mode`` of :data:`MODES`).  A quick
    scenario is survived as a margin's run is (:func:`~quadhzd.playback.margins.kept_walking`:
    no fall, at least half the designed speed).  ``reuse``: an earlier :class:`PhysicsCheck`
    of the same input, mode, laws and run length, whose input measurement is taken instead of
    playing the input again (several results against one input)."""
    mode = check_mode(mode)
    say = log or (lambda _m: None)
    seconds = float(QUICK_SECONDS if seconds is None else seconds)
    chk = PhysicsCheck(mode, law, seconds, law_before=law_before or law)
    if mode == "none":
        return chk
    t = time.perf_counter()
    if reuse is not None and (reuse.mode, reuse.law, reuse.law_before, float(reuse.seconds)) != (
            mode, law, law_before or law, seconds):
        raise ValueError("reuse: a physics check of another mode, law or run length")
    for name, gait, lw in (("input", before, law_before or law), ("result", after, law)):
        if name == "input" and reuse is not None:
            chk.before, chk.detail["input"] = dict(reuse.before), reuse.detail.get("input")
            continue
        if mode == "quick":
            scen = parse_scenarios(QUICK_SCENARIOS, gait, seconds, option="validate")
            res = run_suite(gait, robot, controllers=(lw,), scenarios=scen, seconds=seconds,
                            workers=workers)
            got = {r.scenario: kept_walking(r) for r in res.rows}
            detail = [r.as_dict() for r in res.rows]
            say(f"[physics] {name}: survived {sum(got.values())} of {len(got)} quick scenarios "
                f"under {lw}")
        else:
            res = find_margins(gait, robot, controllers=(lw,), seconds=seconds, workers=workers)
            got = {m.family: m.value for m in res.margins}
            detail = [m.as_dict() for m in res.margins]
            say(f"[physics] {name}: margins under {lw}: "
                + ", ".join(f"{f} {_txt(v)}" for f, v in got.items()))
        setattr(chk, "before" if name == "input" else "after", got)
        chk.detail[name] = detail
    if mode == "quick":
        chk.worse = sum(chk.after.values()) < sum(chk.before.values())
    else:
        down, up = chk.score()
        chk.worse = down > up
    chk.wall = time.perf_counter() - t
    return chk


def physics_for(mode="quick", seconds=None):
    """The ``physics`` argument of :func:`quadhzd.stability.gait_stability.stabilize` for
    ``mode`` (None for ``"none"``): ``check(before, after, robot, law=, workers=, log=)``."""
    mode = check_mode(mode)
    if mode == "none":
        return None
    return functools.partial(physics_check, mode=mode, seconds=seconds)


__all__ = ["physics_for", "MODES", "QUICK_SCENARIOS", "QUICK_SECONDS", "PhysicsCheck", "physics_check",
           "default_mode", "check_mode", "require_mujoco", "mujoco_available"]
