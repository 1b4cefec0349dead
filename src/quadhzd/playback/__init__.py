"""Play a designed gait back in MuJoCo under the paper's time-based PD law (Section IV, eq. 9).

::

    res = playback(Gait.load("trot.npz"), load_robot("vision60"), seconds=20.0,
                   log_csv="run.csv", plot_png="run.png")
    print(res.summary())

The simulated robot (:func:`build_mjcf`) comes from the same URDF as the Pinocchio model: a
free joint on the root body, one torque motor per actuated joint (limited to
``robot.effort_limit``), one contact sphere per foot and a ground plane of friction ``mu``;
all other geometry is stripped.  The plane sits at ``z = -foot_radius``, so a foot *frame* at
``z = 0`` (the point-foot model) is a sphere resting on the ground: no height offset.

Coordinates (:class:`MjcfLayout`, exact both ways): our ``q = (x, y, z, yaw, pitch, roll,
joints)``, ``R = Rz(yaw) Ry(pitch) Rx(roll)``, ``dq = d/dt q``; MuJoCo's free joint has
``qpos = (position, quaternion w x y z)``, ``qvel = (world linear velocity, body angular
velocity)`` and ``omega_body = E(pitch, roll) (yaw', pitch', roll')`` (:func:`euler_rate_matrix`).

Control: ``u = clip(-Kp (q_a - B(t)) - Kd (dq_a - dB(t)) [+ u_ff(t)])``, switched by *time*:
domain ``v`` of half cycle ``h`` is active on ``[h T + s_v, h T + s_v + T_v)`` (``T_v`` the
domain durations, ``s_v`` their partial sums, ``T`` the half period) with phase
``tau = (t - h T - s_v) / T_v``; odd halves use the relabeled (mirrored) outputs of the
designed half, and the cycle repeats with period ``2 T``.  MuJoCo decides the contacts.  The
PD runs inside MuJoCo's actuators with the ``implicitfast`` integrator (damping implicit; an
explicit PD at 0.5 ms chatters on straight swing legs, see :func:`build_mjcf`).

Choices, one for every gait and robot (never tuned per gait):

* **Desired trajectory**: the Bezier outputs ``alpha`` when they reproduce the gait's joint
  rows to within ``BEZIER_TOL`` rad in every domain (``desired="auto"``), else a cubic
  Hermite interpolation of the ``q``/``dq`` rows (exact at the nodes).
* **Gains** (:func:`default_gains`): ``Kp = m g h / (2 delta)``, ``delta = 0.05`` rad (half
  the weight at the standing height ``h`` deflects a joint by 0.05 rad under PD alone;
  Vision 60: 1032 N m/rad) and ``Kd = 2 sqrt(Kp I_hp)`` (critically damped swing leg,
  ``I_hp`` the hip-pitch diagonal of the mass matrix at the standing pose; Vision 60:
  11.9 N m s/rad),
  on all 12 joints in every domain (the domains' "actuated" flags resolve the IO
  controller's redundancy; the robot's PD drives every motor).  Without feed-forward the
  torque comes only through the tracking error, so a softer PD lets the stance knees sag
  (on the amble, enough to tip it nose up); 0.05 rad keeps a margin on every shipped gait.
* **Feed-forward**: off by default: eq. 9 as run on the robot, so that the torques compare
  with the paper's 7.73 / 9.46 / 16.17 N m.  ``feedforward=True`` adds the designed ``u(t)``
  (it removes the PD's static error); the ``vc+ff`` law does the same on the outputs.
* **Fall**: body height below ``FALL_HEIGHT`` x standing height, or |roll| or |pitch| above
  ``FALL_TILT``.

The package is four modules: :mod:`.scene` (the MuJoCo model and coordinates), :mod:`.reference`
(desired outputs), :mod:`.laws` (the feedback laws) and :mod:`.run` (the run and its result),
with :mod:`.robustness` (the scenario suite) on top; this package re-exports their public names.
"""

import sys as _sys

from .. import _PlaybackPackage
from ..sim.control import GAIN_DEFLECTION, G, default_gains  # noqa: F401  (the one PD gain rule)
from .laws import (  # noqa: F401
    CONTACT_MAX_FRAC,
    CONTACT_MIN_FRAC,
    ENGINE_PROBE,
    IO_CONTACT_MODEL,
    IO_LINEARIZATIONS,
    LIFT_FORCE_FRAC,
    STRIKE_FORCE,
    MujocoDynamics,
    VCController,
)
from .reference import (  # noqa: F401
    BEZIER_TOL,
    GaitOutputs,
    Reference,
)
from .run import (  # noqa: F401
    FALL_HEIGHT,
    FALL_TILT,
    GROUPS,
    PAPER_MEAN_TORQUE,
    PlaybackResult,
    playback,
)
from .scene import (  # noqa: F401
    CONTACT_SOLIMP,
    CONTACT_SOLREF,
    DEFAULT_FOOT_RADIUS,
    SINK_SETTLE,
    MjcfLayout,
    build_mjcf,
    build_spec,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_to_quat,
    from_mujoco,
    quat_to_euler,
    static_sink,
    to_mujoco,
)

# called, the package is the public function quadhzd.api.playback: `quadhzd.playback(gait)`
# (the name cannot be both a package and a function otherwise; see quadhzd/__init__.py)
_sys.modules[__name__].__class__ = _PlaybackPackage
