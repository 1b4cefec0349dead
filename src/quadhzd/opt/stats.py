"""What a solve of the gait NLP reports (:class:`SolveStats`), whichever solver ran it (Ipopt:
:mod:`.solve`; FATROP: :mod:`.fatrop`)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SolveStats:
    label: str
    status: str
    success: bool
    iterations: int
    wall_time: float  # the whole stage: building the solver, then solving
    t_setup: float  # until the first iterate: building the solver, generating derivatives
    t_function: float  # inside the solver: function, Jacobian and Hessian evaluations
    t_ipopt: float  # the rest: the solver's KKT factorizations, line search (wall - setup - function)
    cost: float
    n_variables: int
    n_constraints: int
    worst: list = field(default_factory=list)
    derivatives: str = ""  # how the Jacobian and Hessian were computed
    solver: str = "ipopt"  # SolverOptions.solver
    t_linear: float | None = None  # FATROP: its search directions (the Riccati factorizations and solves)

    def as_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
