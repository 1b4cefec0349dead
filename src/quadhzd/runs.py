"""Closed-loop runs of a designed gait in our hybrid simulator (``quadhzd simulate``).

The controller is the gait's own: the IO-linearizing controller with its Bezier outputs and
epsilon, or the paper's time-based PD law (eq. 10) with the one gain formula of
:func:`quadhzd.playback.default_gains` (never tuned per gait).  A perturbation is a random
velocity change of relative size ``perturb`` in the null space of the stance-foot Jacobian, so
the perturbed state still satisfies the contact constraints (a push).
"""

from __future__ import annotations

import numpy as np

from .control import BezierOutputs, IOController, PDController
from .hybrid import builtin_cycle
from .sim import simulate


def gait_controller(robot, gait, kind="io", epsilon=None, cycle=None):
    cycle = cycle or builtin_cycle(gait.gait)
    outputs = BezierOutputs(gait.alpha, [d["duration"] for d in gait.meta["domains"]])
    if kind == "io":
        return cycle, IOController(robot, cycle, outputs, epsilon or gait.epsilon)
    if kind == "pd":
        from .playback import default_gains

        kp, kd = default_gains(robot)
        return cycle, PDController(robot, cycle, outputs, kp, kd)
    raise ValueError(f"--controller: expected 'io' or 'pd', got '{kind}'")


def perturbed_start(robot, gait, perturb=0.0, seed=0, cycle=None):
    """The gait's first state with a contact-consistent velocity perturbation."""
    cycle = cycle or builtin_cycle(gait.gait)
    x0 = np.concatenate([gait.q[0], gait.dq[0]])
    if perturb <= 0:
        return x0
    legs = list(cycle.domains[0].stance)
    j = robot.foot_jacobians(gait.q[0], legs)
    null = np.linalg.svd(j)[2][j.shape[0]:].T if legs else np.eye(robot.nq)
    rng = np.random.default_rng(seed)
    scale = perturb * max(np.linalg.norm(gait.dq[0]), 1.0)
    dv = null @ (null.T @ rng.normal(0.0, 1.0, robot.nq))
    x0[robot.nq:] += scale * dv / max(np.linalg.norm(dv), 1e-12)
    return x0


def simulate_gait(robot, gait, steps=50, perturb=0.0, controller="io", seed=0, switching="state", epsilon=None):
    """Run ``steps`` half cycles from the (perturbed) start; returns the sim Trajectory."""
    if steps < 1:
        raise ValueError(f"--steps: must be >= 1, got {steps}")
    if perturb < 0:
        raise ValueError(f"--perturb: must be >= 0, got {perturb}")
    cycle, ctl = gait_controller(robot, gait, controller, epsilon)
    x0 = perturbed_start(robot, gait, perturb, seed, cycle)
    return simulate(robot, cycle, ctl, x0, steps=steps, switching=switching)
