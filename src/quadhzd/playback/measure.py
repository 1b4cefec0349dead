"""The per-half-cycle contraction of a law measured in MuJoCo, to set beside the spectral radius
of the Poincare map that the stability layer predicts (``quadhzd analyze --measure mujoco``).

Two MuJoCo runs of the same gait under the same law: undisturbed, and with a small shove of the
base (default 2 N s forward over 0.1 s at ``push_time``, :class:`~quadhzd.playback.robustness.
Scenario`).  At the end of every half cycle (:attr:`~quadhzd.playback.PlaybackResult.
section_times`: the switch whose edge relabels; for the time-switched pd law every half period)
the two states are compared after the symmetry reduction of the section
(:func:`quadhzd.model.section.normalize_state`, x, y and yaw dropped): ``e_k = |N(x_k) -
N(x0_k)|``, the k-th section of each run.  The mirror between half cycles is a signed
permutation, so ``e_k`` is the norm of the analysis's reduced error; for a linear map it
shrinks by ``|lambda_max|`` per half cycle once the dominant mode leads.  The measured
contraction is ``exp(slope)`` of a least-squares line through ``log e_k`` over ``half_cycles``
sections, starting one section after the shove ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import QuadhzdError
from ..model.section import keep, normalize_state
from .robustness import Scenario
from .run import playback
from .scene import PHYSICS_TIMESTEP

PUSH = 2.0  # N s
PUSH_TIME = 3.0  # s: after the start's transient
HALF_CYCLES = 12


@dataclass
class Contraction:
    """``errors[k]`` the reduced section error of the k-th half cycle after the shove,
    ``contraction`` the fitted factor per half cycle (NaN if a run fell before the window
    ended); ``fell`` names the run that fell."""

    law: str
    push: float
    push_time: float
    errors: list = field(default_factory=list)
    section_times: list = field(default_factory=list)
    contraction: float = float("nan")
    fell: str = ""
    timestep: float = PHYSICS_TIMESTEP  # MuJoCo's physics step of both runs [s]

    @property
    def ratios(self):
        e = np.asarray(self.errors, float)
        return list(e[1:] / e[:-1]) if e.size > 1 else []

    def as_dict(self):
        c = self.contraction
        return {"law": self.law, "push": float(self.push), "push_time": float(self.push_time),
                "errors": [float(x) for x in self.errors],
                "section_times": [float(x) for x in self.section_times],
                "ratios": [float(x) for x in self.ratios],
                "contraction": float(c) if math.isfinite(c) else None, "fell": self.fell,
                "physics_timestep": float(self.timestep)}


def _section_states(res, times):
    """Reduced, normalized states of ``res`` at the logged rows nearest to ``times``."""
    idx = np.clip(np.searchsorted(res.t, np.asarray(times) - 1e-9), 0, res.t.size - 1)
    x = np.hstack([res.q[idx], res.dq[idx]])
    k = keep(res.q.shape[1])
    return np.array([normalize_state(r)[k] for r in x])


def measure_contraction(gait, robot, law="vc", *, push=PUSH, push_time=PUSH_TIME,
                        half_cycles=HALF_CYCLES, timestep=PHYSICS_TIMESTEP) -> Contraction:
    """The per-half-cycle contraction of ``law`` (``pd``, ``vc``, ``vc+ff``, ``io``) in MuJoCo after a
    forward shove of ``push`` N s (see the module docstring)."""
    if not (math.isfinite(push) and push > 0):
        raise QuadhzdError(f"push must be a positive number of N s, got {push!r}")
    if int(half_cycles) != half_cycles or half_cycles < 2:
        raise QuadhzdError(f"half_cycles must be an integer >= 2, got {half_cycles!r}")
    half = float(gait.step_period)
    # compare mid-way through the half cycle's first domain, away from the impacts (in MuJoCo's
    # soft contacts a section right after a touchdown sees the impact's velocity transient)
    offset = 0.5 * float(gait.t[gait.domain == gait.domain[0]][-1] - gait.t[0])
    window = 0.1
    seconds = push_time + window + (half_cycles + 3) * half
    kw = dict(seconds=seconds, controller=law, log_rate=1.0 / timestep, timestep=timestep)
    base = playback(gait, robot, **kw)
    shove = Scenario("shove", f"{push:g} N s forward at {push_time:g} s", push=(push, 0.0),
                     push_time=push_time, push_window=window)
    pushed = playback(gait, robot, scenario=shove, **kw)
    out = Contraction(law, float(push), float(push_time), timestep=float(timestep))
    if not base.survived or not pushed.survived:
        out.fell = "undisturbed" if not base.survived else "shoved"
    n = min(len(base.section_times), len(pushed.section_times))
    after = [k for k in range(n) if pushed.section_times[k] >= push_time + window]
    if not after:
        return out
    ks = after[1:1 + half_cycles]
    if len(ks) < 2:
        return out
    xb = _section_states(base, [base.section_times[k] + offset for k in ks])
    xp = _section_states(pushed, [pushed.section_times[k] + offset for k in ks])
    e = np.linalg.norm(xp - xb, axis=1)
    out.errors = [float(x) for x in e]
    out.section_times = [float(pushed.section_times[k]) for k in ks]
    if len(ks) == half_cycles and np.all(e > 0):
        slope = np.polyfit(np.arange(e.size), np.log(e), 1)[0]
        out.contraction = float(math.exp(slope))
    return out


__all__ = ["Contraction", "measure_contraction"]
