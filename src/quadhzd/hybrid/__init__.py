"""The hybrid model of quadrupedal locomotion (paper Section II) as data plus maps.

A gait is a directed cycle of :class:`Domain` s (which feet stand, which motors act) joined by
:class:`Edge` s (lift-off, impact, or both at once, optionally followed by the left/right
relabeling).  Built-in cycles are *half cycles*: the relabeling at the last edge completes them
(the paper's m x 2 notation).  Everything here is immutable data; the maps are functions of a
:class:`quadhzd.model.robot.Robot`.

Defining another contact sequence is a few lines, e.g. a pace (lateral pairs, with flight)::

    pace = GaitCycle("pace", (
        Domain("D1", ("FL", "RL")),
        Domain("F1", (), ),
    ), (
        Edge("D1", "F1", lift=("FL", "RL")),
        Edge("F1", "D1", strike=("FR", "RR"), relabel=True),
    ), allow_flight=True)

The layer is four modules: :mod:`.cycle` (domains, edges, guards, cycles and their JSON form),
:mod:`.gaits` (the presets with their NLP defaults), :mod:`.maps` (constrained dynamics, impacts,
resets) and :mod:`.schedule` (which feet stand when); this package re-exports their public names.
"""

from .cycle import (
    Domain,
    Edge,
    GaitCycle,
    Guard,
    default_motors,
    edge_guard,
    mirror_cycle,
    mirror_feet,
)
from .gaits import (
    DEFAULTS,
    GAITS,
    amble,
    bound,
    builtin_cycle,
    gait_defaults,
    gallop,
    pace,
    pronk,
    standing,
    trot,
    walk,
)
from .maps import (
    actuation_matrix,
    apply_edge,
    constrained_dynamics,
    control_affine,
    dynamics_function,
    impact_map,
)
from .schedule import contact_schedule, foot_intervals

__all__ = [
    "Domain", "Edge", "GaitCycle", "Guard", "default_motors", "edge_guard",
    "mirror_cycle", "mirror_feet", "DEFAULTS", "GAITS", "amble", "bound", "builtin_cycle",
    "gait_defaults", "gallop", "pace", "pronk", "standing", "trot", "walk", "actuation_matrix",
    "apply_edge", "constrained_dynamics", "control_affine", "dynamics_function", "impact_map",
    "contact_schedule", "foot_intervals",
]
