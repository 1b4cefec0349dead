"""Contact schedules of a cycle in time: which feet stand when over the full cycle."""

from __future__ import annotations

from ..model.robot import LEGS
from .cycle import mirror_feet


def contact_schedule(cycle, durations):
    """The full cycle (half cycle, then its mirror) as [(t0, t1, stance set, domain, mirrored)]."""
    seq, t = [], 0.0
    for mirrored in (False, True):
        for v, (d, dur) in enumerate(zip(cycle.domains, durations)):
            stance = mirror_feet(d.stance) if mirrored else d.stance
            seq.append((t, t + float(dur), set(stance), v, mirrored))
            t += float(dur)
    return seq, t


def foot_intervals(cycle, durations, stance=True, periods=(-1, 0, 1, 2)):
    """Per physical foot, its merged stance (or swing) intervals over several full cycles."""
    seq, period = contact_schedule(cycle, durations)
    out = {}
    for leg in LEGS:
        ivs = []
        for k in periods:
            for a, b, st, _, _ in seq:
                if (leg in st) == stance:
                    a, b = a + k * period, b + k * period
                    if ivs and abs(ivs[-1][1] - a) < 1e-12:
                        ivs[-1] = (ivs[-1][0], b)
                    else:
                        ivs.append((a, b))
        out[leg] = ivs
    return out, period

