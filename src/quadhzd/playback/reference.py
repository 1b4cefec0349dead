"""The desired outputs of a stored gait in time (the Bezier outputs or a Hermite fit of the
joint rows) and per domain (:class:`GaitOutputs`, for the output-feedback laws)."""

from __future__ import annotations

import numpy as np

from ..errors import QuadhzdError
from ..model.bezier import basis_matrix, bezier_time
from ..sim.runs import FeedForward, StoredOrbit, controller_kind

BEZIER_TOL = 0.02  # rad: max |B_v(tau_k) - q_a,k| over the rows for "auto" to use the Bezier


# ============================================================================ reference
def _bezier_basis(tau, degree, order=0):
    """(N, degree+1) Bezier basis (or its ``order``-th tau-derivative) at phases ``tau``."""
    return basis_matrix(tau, degree, order)


def _hermite(s, h, q0, q1, v0, v1):
    """Cubic Hermite value and time derivative at normalized times ``s`` (N, 1), step ``h``."""
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    safe = np.where(h > 0, h, 1.0)
    val = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
    der = np.where(h > 0, (d00 * q0 + d01 * q1) / safe + d10 * v0 + d11 * v1, v0)
    return np.where(h > 0, val, q0), der


class Reference:
    """Time-based desired outputs of a gait, in the robot's actuated-joint order.

    ``sample(t) -> (qd, dqd, u_ff, half, domain)`` at simulation times ``t >= 0`` (``t = 0`` is
    the gait's first row); see the module docstring for the domain switching and the choice
    between Bezier outputs and row interpolation (``source``, ``bezier_error``).
    """

    def __init__(self, gait, robot, desired="auto"):
        self.durations = np.array(gait.durations, float)
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.half_period = float(self.durations.sum())
        names, q_names = list(gait.layout.actuated), list(gait.layout.q_names)
        if sorted(names) == sorted(robot.actuated_names):
            order = np.array([names.index(n) for n in robot.actuated_names])
        else:
            order = np.arange(len(robot.actuated_names))
        cols = ([q_names.index(a) for a in names] if all(a in q_names for a in names)
                else list(range(6, 6 + len(names))))
        self.order = order  # robot joint j is gait actuated index order[j]
        self.cols = np.asarray(cols)[order]  # q column of robot joint j
        rel = gait.mirror  # the file's mirror, in its column order
        q_perm, q_sign = rel.q_perm, rel.q_sign
        col_to_j = {int(c): j for j, c in enumerate(self.cols)}
        self.mirror_perm = np.array([col_to_j[int(q_perm[c])] for c in self.cols])
        self.mirror_sign = q_sign[self.cols]
        u_perm, u_sign = rel.u_perm, rel.u_sign
        inv = np.argsort(order)
        self.u_mirror_perm = inv[u_perm[order]]
        self.u_mirror_sign = u_sign[order]
        self.alpha = np.asarray(gait.alpha, float)[:, order, :]
        self.t, self.q = np.asarray(gait.t, float), np.asarray(gait.q, float)
        self.dq, self.u = np.asarray(gait.dq, float), np.asarray(gait.u, float)[:, order]
        self.domain = np.asarray(gait.domain)
        self.rows = [np.flatnonzero(self.domain == v) for v in range(len(self.durations))]
        for v, r in enumerate(self.rows):
            if r.size < 2:
                raise QuadhzdError(f"gait domain {v}: needs at least 2 rows, has {r.size}")
        self.bezier_error = self._bezier_error()
        if desired not in ("auto", "bezier", "rows"):
            raise QuadhzdError(f"desired must be 'auto', 'bezier' or 'rows', got {desired!r}")
        if desired == "auto":
            desired = "bezier" if self.bezier_error <= BEZIER_TOL else "rows"
        self.source = desired

    def _bezier_error(self):
        if not np.any(self.alpha):
            return float("inf")
        worst = 0.0
        for v, r in enumerate(self.rows):
            tau = np.clip((self.t[r] - self.t[r[0]]) / self.durations[v], 0.0, 1.0)
            basis = _bezier_basis(tau, self.alpha.shape[2] - 1)
            worst = max(worst, float(np.abs(basis @ self.alpha[v].T - self.q[r][:, self.cols]).max()))
        return worst

    def _half(self, th):
        """Designed-half (qd, dqd, u_ff, domain) at times ``th`` (N,) in [0, half_period]."""
        n, nj = th.size, len(self.cols)
        vs = np.clip(np.searchsorted(self.starts, th, side="right") - 1, 0, len(self.durations) - 1)
        qd, dqd, uff = np.zeros((n, nj)), np.zeros((n, nj)), np.zeros((n, nj))
        for v, r in enumerate(self.rows):
            sel = np.flatnonzero(vs == v)
            if not sel.size:
                continue
            tl = np.clip(th[sel] - self.starts[v], 0.0, self.durations[v])
            tr = self.t[r] - self.t[r[0]]
            # segment k with tr[k] <= tl < tr[k+1]; duplicated rows give zero-length segments
            k = np.clip(np.searchsorted(tr, tl, side="right") - 1, 0, r.size - 2)
            i0, i1 = r[k], r[k + 1]
            h = (tr[k + 1] - tr[k])[:, None]
            s = np.where(h > 0, (tl[:, None] - tr[k][:, None]) / np.where(h > 0, h, 1.0), 0.0)
            s = np.clip(s, 0.0, 1.0)  # rows spanning less than T_v: hold the last row
            uff[sel] = (1 - s) * self.u[i0] + s * self.u[i1]
            if self.source == "bezier":
                tau, deg = tl / self.durations[v], self.alpha.shape[2] - 1
                qd[sel] = _bezier_basis(tau, deg) @ self.alpha[v].T
                dqd[sel] = _bezier_basis(tau, deg, 1) @ self.alpha[v].T / self.durations[v]
            else:
                c = self.cols
                qd[sel], dqd[sel] = _hermite(s, h, self.q[i0][:, c], self.q[i1][:, c],
                                             self.dq[i0][:, c], self.dq[i1][:, c])
        return qd, dqd, uff, vs

    def sample(self, t):
        """(qd, dqd, u_ff, half, domain) at simulation times ``t`` (N,): arrays (N, 12), (N,)."""
        t = np.atleast_1d(np.asarray(t, float))
        tc = np.mod(t, 2.0 * self.half_period)
        half = (tc >= self.half_period).astype(int)
        qd, dqd, uff, vs = self._half(np.minimum(tc - half * self.half_period, self.half_period))
        m = half == 1
        qd[m] = self.mirror_sign * qd[m][:, self.mirror_perm]
        dqd[m] = self.mirror_sign * dqd[m][:, self.mirror_perm]
        uff[m] = self.u_mirror_sign * uff[m][:, self.u_mirror_perm]
        return qd, dqd, uff, half, vs


class GaitOutputs:
    """The file's virtual constraints ``y = H_v (q - q*_v(s))`` (12 rows, robot joint order).

    Stabilized gait (its controller's ``H0`` and recorded orbit, see :mod:`quadhzd.sim.runs`): ``H_v`` the
    stored ``H0[v]`` and ``q*`` the orbit (splines of :class:`quadhzd.sim.runs.StoredOrbit`), i.e.
    desired ``H0 q*, H0 dq*, H0 ddq*``.  Otherwise ``H_v`` selects the joints and the desired
    signal is the Bezier ``B_v(s / T_v)``.  The domain's active motors' rows are the IO
    controller's outputs; the PD law ``vc`` uses all 12 rows (every motor, as ``pd``), so the
    zero rows a stabilized ``H0`` has for the motors that are off become those joints' rows.
    """

    def __init__(self, gait, robot):
        if list(gait.layout.actuated) != list(robot.actuated_names):
            raise QuadhzdError("vc/io playback needs the gait's actuated joints in the robot's order")
        cycle = gait.cycle
        self.durations = np.array(gait.durations, float)
        self.V = len(self.durations)
        self.stance = [tuple(d.stance) for d in cycle.domains]
        self.masks = [d.motor_mask() for d in cycle.domains]
        self.edges = [cycle.edge_from(d.name) for d in cycle.domains]  # the edge out of each domain
        self._index = cycle.index
        self.epsilon = float(gait.epsilon)
        self.mu = gait.solve.mu  # the friction the gait was designed for
        self.kind = controller_kind(gait, "io")
        n = robot.nq
        if self.kind == "stabilized":
            self.H = np.array(gait.controller.H0, float)
            for v, mask in enumerate(self.masks):  # a motor that is off has a zero row in H0;
                self.H[v][~mask] = np.eye(n)[robot.actuated[~mask]]  # vc holds its joint
            self.orbit = StoredOrbit(gait.controller.orbit, self.V)
            q0, dq0 = self.orbit.q[0](0.0), self.orbit.dq[0](0.0)
        else:
            self.H = np.tile(np.eye(n)[robot.actuated], (self.V, 1, 1))
            self.orbit = None
            self.alpha = np.array(gait.alpha, float)  # this object's own (the gait's is read-only)
            q0, dq0 = np.asarray(gait.q[0], float), np.asarray(gait.dq[0], float)
        if self.H.shape != (self.V, robot.nu, n):
            raise QuadhzdError(f"gait file: H0 has shape {self.H.shape}, expected "
                               f"({self.V}, {robot.nu}, {n})")
        if np.any(self.H[:, :, [0, 1, 3]]):
            raise QuadhzdError("gait file: H0 uses x, y or yaw (outputs must not depend on them)")
        self.q0, self.dq0 = q0, dq0
        self.feedforward = FeedForward(gait, self.V)  # vc+ff: the designed torques u*(v, s)

    def desired(self, v, s):
        """(b, db, ddb) of all 12 rows of domain v at local time s.

        Past the domain's duration (a late touchdown under contact switching) the signal is
        continued linearly: ``b(T) + db(T) (s - T)``, ``db(T)``, 0 -- the swing foot keeps its
        final velocity towards the ground.  (The Bezier or spline polynomial itself diverges
        fast: at 5 ms past the end of the amble, its cubic continuation is 18 mrad and 7.7
        rad/s away from the linear one.)"""
        tv = float(self.durations[v])
        if s > tv:
            b, db, ddb = self.desired(v, tv)
            return b + db * (s - tv), db, np.zeros_like(ddb)
        if self.orbit is not None:
            return self.orbit.desired(v, s, self.H[v])
        return bezier_time(self.alpha[v], s, self.durations[v])

    def edge(self, v):
        """(target domain index, relabel, striking feet, lifting feet) of the edge out of domain v."""
        e = self.edges[v]
        return self._index(e.target), bool(e.relabel), list(e.strike), list(e.lift)
