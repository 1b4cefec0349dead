"""Robot-independent stability core: hybrid flows, Poincare Jacobians, iterative BMI.

Only numpy / scipy / cvxpy are used here (no Pinocchio, no CasADi, no other quadhzd module);
robot-specific Poincare maps are built on top by passing callables (e.g. CasADi Functions).

- :mod:`.hybrid_flow`: :class:`Phase`, :func:`flow`, :func:`return_map`,
  :func:`jacobian_variational`, :func:`jacobian_fd`, :func:`sensitivity`, :func:`linearize`,
  :func:`fixed_point`, :func:`jacobian_at`, :func:`make_evaluate`.
- :mod:`.bmi`: :func:`lmi_step`, :func:`ccp_step`, :func:`lyapunov_matrix`, and the
  trust-region iterative BMI on a parametrized linear map ``A(xi)`` as :func:`bmi_stabilize`
  (``quadhzd.stability.core.bmi.stabilize``; ``stabilize`` here is the same function under its
  old name).  The gait-level stabilizer is :func:`quadhzd.stabilize`
  (:func:`quadhzd.stability.gait_stability.stabilize`), a pipeline of the stages
  :mod:`.analysis` (fixed point, linearization), :mod:`.synthesis` (IO gain, BMI driver) and
  :mod:`.verification` (check runs, region estimate, on any ``concurrent.futures.Executor``).
"""

from .core.hybrid_flow import (  # noqa: F401
    FlowResult,
    GuardNotReachedError,
    HybridFlowError,
    Linearization,
    Phase,
    PhaseFlow,
    fixed_point,
    flow,
    jacobian_at,
    jacobian_fd,
    jacobian_variational,
    linearize,
    make_evaluate,
    return_map,
    sensitivity,
)

try:  # cvxpy is a hard dependency of the package, but keep the flow usable without it
    from .core.bmi import (  # noqa: F401
        CCPStepResult,
        LMIStepResult,
        StabilizeResult,
        ccp_step,
        certified_rate,
        lmi_step,
        lyapunov_matrix,
        spectral_radius,
    )
    from .core.bmi import stabilize as bmi_stabilize  # noqa: F401  (the robot-free BMI)

    stabilize = bmi_stabilize  # the old name of bmi_stabilize, kept working
except ImportError:  # pragma: no cover
    pass
