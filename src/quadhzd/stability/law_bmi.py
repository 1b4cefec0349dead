"""The iterative BMI for the deployed ``vc+ff`` law (PD on the outputs plus the feed-forward
torques, contact switching, as :mod:`quadhzd.playback` runs it).

Why it can be done for this law and not for ``vc``: under ``vc`` the orbit is where the PD's
tracking error carries the robot, so it moves whenever the outputs or the gains change, and
each BMI step would need a new fixed point.  Under ``vc+ff`` the controller is written with
its own recorded orbit (:func:`record_orbit`): the outputs ``y = H_v(xi) (q - q*(s))``
vanish on ``q*`` *whatever* ``xi``, and the feed-forward is the torque along that orbit
(extra ``orbit_u``, :class:`quadhzd.sim.runs.FeedForward`), so ``q*`` is the closed loop's
orbit for every ``xi`` (up to the splines of the recording), as it is for the IO law.  Only the
variational equations depend on ``xi``.

The parameters (:func:`structure`, the ``"body"`` structure of the IO law): for every domain
and every motor that the domain actuates, the output's coefficients on the body pitch and roll,
``H_v[j, c] = delta_jc + xi`` (``c`` the pitch or roll column): attitude feedback through the
legs.  The rows of the motors that are off keep selecting their joints.

Sensitivity of the field (:meth:`LawSensitivity.dJ_dxi`): ``u = u_ff - Kp y - Kd dy`` gives
``du/dx = -[Kp H, Kd H]`` on the motors not at their clip, and ``dz/dx = -K^-1 (dR/dx -
[B du/dx; 0])`` (:class:`quadhzd.stability.poincare.TorqueLawField`).  On the orbit the state,
the accelerations and the forces do not depend on ``xi``, so only ``du/dx`` does:
``d(dz/dx)/dH[j, c] = -(K^-1 [B e_j; 0]) [Kp_j e_c^T, Kd_j e_c^T]``, a rank-one term.  The
guards of the shipped gaits' domains (a strike's foot height, a time rule) do not depend on
``xi`` either, so their saltation matrices do not; a domain that ends on its lift-off force
guard has a saltation that does (:meth:`LawSensitivity._dPi`: the guard's gradient is the
force's, which the outputs change).  ``dA/dxi`` then follows by the product rule over the
domains, each domain's ``dPhi/dxi = int Phi(T, s) dJ/dxi(s) Phi(s, 0) ds`` by quadrature along
the one recorded orbit (rank one per parameter: no ``p n^2`` variational states).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..hybrid import edge_guard
from ..io.parts import RecordedOrbit, StabilizedController
from ..sim.runs import law_controller
from .analysis import LAW_RTOL, LAW_TOL, _add_pieces, _analysis, _fixed_point, _linearize
from .core import hybrid_flow as hf
from .core.bmi import gain_bound, least_feedback, robust_stabilize
from .core.bmi import stabilize as bmi_stabilize
from .poincare import LawPoincare, XiStructure

LAW = "vc+ff"
SAMPLES = 200  # recorded orbit samples per domain
RTOL = 1e-10
BMI_RTOL = 1e-8  # the BMI's variational integrations (the certificate of the result: RTOL)
QUAD_PANELS = 20  # Gauss-Legendre panels (5 nodes each) of a domain's sensitivity quadrature
PUSH_UNIT = 10.0  # N s: one unit of a push input of the map (LawSensitivity.disturbance_names)
GROUND_UNIT = 0.01  # m: one unit of a ground-height input


def structure(robot, cycle):
    """The ``xi`` of :mod:`this module <quadhzd.stability.law_bmi>` (an
    :class:`~quadhzd.stability.poincare.XiStructure` of kind ``"body"``)."""
    return XiStructure.build(robot, cycle, "body")


def output_matrix(robot, cycle, st, xi):
    """``H`` (V x nu x nq) of ``xi``: the joint selection plus ``xi`` at the structure's
    entries (row = the motor's joint)."""
    V, n = len(cycle.domains), robot.nq
    H = np.tile(np.eye(n)[robot.actuated], (V, 1, 1))
    xi = np.zeros(st.size) if xi is None else np.asarray(xi, float).reshape(-1)
    if xi.size != st.size:
        raise ValueError(f"xi: expected {st.size} values, got {xi.size}")
    for j in range(st.size):
        H[st.domain[j], st.joint[j], st.col[j]] += xi[j]
    return H


def record_orbit(lp, x_star, samples=SAMPLES):
    """The orbit of ``lp`` (a :class:`LawPoincare`) from ``x_star`` as the arrays of a
    stabilized file's recorded orbit (:func:`law_gait` makes them a
    :class:`~quadhzd.io.parts.RecordedOrbit`): ``orbit_t`` (global time from 0), ``orbit_q``,
    ``orbit_dq``, ``orbit_ddq``, ``orbit_u`` (the torque the law applies there) and ``orbit_domain``, ``samples`` per
    domain from its start to its end."""
    res = hf.flow(lp.phases(), x_star, rtol=RTOL, atol=RTOL)
    n = lp.n
    t, q, dq, ddq, u, dom = [], [], [], [], [], []
    t0 = 0.0
    for v, pf in enumerate(res.phases):
        for s in np.linspace(0.0, pf.s_end, samples):
            x = np.asarray(pf.dense(s), float)
            ev = lp.field.eval(v, s, x, jac=False)
            t.append(t0 + s), q.append(x[:n]), dq.append(x[n:])
            ddq.append(ev["qdd"]), u.append(ev["u"]), dom.append(v)
        t0 += pf.s_end
    return {"orbit_t": np.array(t), "orbit_q": np.array(q), "orbit_dq": np.array(dq),
            "orbit_ddq": np.array(ddq), "orbit_u": np.array(u),
            "orbit_domain": np.array(dom, dtype=np.int64)}


def law_gait(g, robot, orbit, st, xi, x_star=None):
    """``g`` with the ``vc+ff`` controller of ``xi`` on the recorded ``orbit`` (the arrays of
    :func:`record_orbit`): ``H0`` (V x nu x nq, every row), the orbit, ``law_xi``,
    ``law_xi_structure`` (and ``law_x_star`` when given), law ``"vc+ff"``.  The input's own
    controller (an io law's ``xi``, ``x_star``, ..., its certificate) goes: this controller is
    not that one, and certifies nothing yet."""
    controller = StabilizedController(
        law=LAW, H0=output_matrix(robot, g.cycle, st, xi),
        orbit=RecordedOrbit(t=orbit["orbit_t"], q=orbit["orbit_q"], dq=orbit["orbit_dq"],
                            ddq=orbit["orbit_ddq"], domain=orbit["orbit_domain"],
                            u=orbit.get("orbit_u")),
        law_xi=np.asarray(xi, float), law_xi_structure=st.as_array(),
        law_x_star=None if x_star is None else np.asarray(x_star, float))
    return replace(g, controller=controller)


class LawSensitivity:
    """``A(xi)`` and ``dA/dxi`` of the ``vc+ff`` map of the controllers :func:`law_gait` writes
    on one recorded ``orbit`` from its fixed point ``x_star`` (module docstring).

    ``rules`` (a ``rule_override`` of :meth:`LawPoincare.pieces`): :meth:`evaluate` gives that
    piece of the map, linearized at the corner (:meth:`LawPoincare.piece_jacobian`: the own
    flow, the other rule's saltation); :meth:`evaluate_pieces` gives several pieces from one
    set of variational integrations."""

    def __init__(self, g, robot, orbit, x_star, st=None, rules=None):
        self.g, self.robot, self.orbit = g, robot, orbit
        self.rules = dict(rules or {})  # one piece of the map (LawPoincare.rule_override)
        self.x_star = np.asarray(x_star, float)
        self.st = st or structure(robot, g.cycle)
        self._flow = None
        self.n_evaluations = 0

    def model(self, xi, rules=None):
        """The :class:`LawPoincare` of the file :func:`law_gait` writes for ``xi`` (with the
        rules of the piece ``rules``, by default this object's: that piece as a map of its own,
        for finite differences)."""
        gx = law_gait(self.g, self.robot, self.orbit, self.st, xi)
        return LawPoincare(self.robot, gx.cycle, law_controller(self.robot, gx, LAW),
                           rule_override=self.rules if rules is None else rules)

    @staticmethod
    def _torque_response(lp, v, s, x):
        """``(K^-1 [B; 0], free)`` of domain ``v`` at ``(s, x)``: the accelerations and forces
        (n + 3k rows) per unit torque of each motor, and the motors not at their clip."""
        n = lp.n
        fld = lp.field
        model = fld.contact[v]
        q, dq = x[:n], x[n:]
        data = model.calc(fld._contact_data[v], q, dq)
        resp = model.solve(data, np.vstack([model.Bv, np.zeros((model.k, model.nu))]))
        return resp, lp.law.law(v, s, q, dq)[1]

    def dJ_dxi(self, lp, v, s, x):
        """``(p, 2n, 2n)``: the derivative of the field's Jacobian in domain ``v`` w.r.t. every
        parameter (zero for the other domains' and for motors at their clip)."""
        n, st, law = self.robot.nq, self.st, lp.law
        resp, free = self._torque_response(lp, v, s, x)
        gq = resp[:n]
        out = np.zeros((st.size, 2 * n, 2 * n))
        for j in np.flatnonzero(st.domain == v):
            r, c = int(st.joint[j]), int(st.col[j])
            if free[r]:
                out[j, n:, c] = -law.kp[r] * gq[:, r]
                out[j, n:, n + c] = -law.kd[r] * gq[:, r]
        return out

    def phases(self, xi):
        """``(lp, phases)``: the map of ``xi`` (its own piece: every rule as deployed) and its
        phases."""
        lp = self.model(xi, rules={})
        return lp, lp.phases()

    def _orbit(self, lp, phases):
        if self._flow is None:  # the orbit does not depend on xi: one flow for all
            self._flow = hf.flow(phases, self.x_star, rtol=RTOL, atol=RTOL)
        return self._flow

    def _dPi(self, lp, k, pf, sel):
        """``dPi_k/dxi`` (``(len(sel), 2n, 2n)``) of domain ``k`` ended by its lift-off force
        guard ``g = lam_row - level``: ``Pi = I - f dg^T / (dg . f + g_s)``; on the orbit ``f``
        and the denominator (the force's rate along the orbit) do not depend on ``xi``, and
        ``d(dg)/dH[j, c] = (K^-1 [B e_j; 0])[n + row] [-Kp_j e_c^T, -Kd_j e_c^T]``."""
        n = self.robot.nq
        n2 = 2 * n
        d = lp.cycle.domains[k]
        foot = edge_guard(lp.cycle.edge_from(d.name)).foot
        row = n + 3 * list(d.stance).index(foot) + 2
        xm = np.asarray(pf.x_minus, float)
        fm, dg, gs = lp.guard_terms(k, pf)
        den = float(dg @ fm) + gs
        law = lp.law
        gfull, free = self._torque_response(lp, k, pf.s_end, xm)
        out = np.zeros((sel.size, n2, n2))
        for i, j in enumerate(sel):
            r, c = int(self.st.joint[j]), int(self.st.col[j])
            if free[r]:
                ddg = np.zeros(n2)
                ddg[c], ddg[n + c] = -law.kp[r], -law.kd[r]
                out[i] = -np.outer(fm, gfull[row, r] * ddg) / den
        return out

    def evaluate(self, xi, sensitivities=True, disturbances=False):
        """``(A_red, dA_red)`` (reduced 33 x 33, ``(p, 33, 33)``; ``dA_red`` None without
        ``sensitivities``) of this object's piece, both from one variational integration per
        domain along the recorded orbit: ``A = prod D_k Pi_k Phi_k`` and ``dA`` by the product
        rule, each domain's ``dPhi_k/dxi`` by quadrature (:meth:`_phi_psi`).  With
        ``disturbances``, ``(A_red, dA_red, B_red, dB_red)`` as well: the map's inputs ``x+ = A
        x + B w`` (:meth:`disturbance_names`) and their sensitivities ``(p, 33, m)``."""
        out = self.evaluate_pieces(xi, [self.rules], sensitivities, disturbances)
        return tuple(None if o is None else o[0] for o in out[:4 if disturbances else 2])

    def evaluate_pieces(self, xi, pieces, sensitivities=True, disturbances=False):
        """:meth:`evaluate` of every piece in ``pieces`` (``rule_override`` dicts, ``{}`` the
        own one) at ``xi``, stacked along a first axis: ``(A, dA, B, dB)`` (None where not
        asked).  The pieces share the flow and its variational integrations (at the corner they
        differ only in the saltation of the domains they override), so several cost about as
        much as one."""
        self.n_evaluations += 1
        lp, phases = self.phases(xi)
        orbit = self._orbit(lp, phases)
        n2 = 2 * self.robot.nq
        domains = []
        for k, (ph, pf) in enumerate(zip(phases, orbit.phases)):
            sel = np.flatnonzero(self.st.domain == k) if sensitivities else np.zeros(0, int)
            phi, psi = self._phi_psi(lp, k, ph, pf, sel)
            D = np.asarray(ph.dreset(pf.x_minus), float).reshape(n2, n2)
            domains.append((sel, phi, psi, D, hf._projection(ph, pf, n2), lp.end_rule(k, pf)))
        outs = [self._compose(lp, phases, orbit, domains, rules, sensitivities, disturbances)
                for rules in pieces]
        return tuple(None if outs[0][i] is None else np.stack([o[i] for o in outs])
                     for i in range(4))

    def _compose(self, lp, phases, orbit, domains, rules, sensitivities, disturbances):
        """``(A_red, dA_red, B_red, dB_red)`` of the piece ``rules`` from the domains'
        ``(sel, Phi, Psi, D, Pi, rule)`` of :meth:`evaluate_pieces`."""
        n2 = 2 * self.robot.nq
        Ms, dMs, ends = [], [], []
        for k, (sel, phi, psi, D, Pi, rule) in enumerate(domains):
            pf = orbit.phases[k]
            if k in rules:
                rule = rules[k]
                Pi = lp.corner_projection(k, pf, rule)
            DP = D @ Pi
            dM = None if psi is None else np.matmul(DP, psi)
            if sel.size and rule == "guard" and lp.rules()[k][0] == "liftoff":
                # the force guard's saltation depends on xi too
                dM = dM + np.matmul(np.matmul(D, self._dPi(lp, k, pf, sel)), phi)
            Ms.append(DP @ phi), dMs.append((sel, dM)), ends.append(rule)
        right = [np.eye(n2)]
        for M in Ms:
            right.append(M @ right[-1])
        A = right[-1]
        left, acc = [None] * len(Ms), np.eye(n2)
        for k in range(len(Ms) - 1, -1, -1):
            left[k], acc = acc, acc @ Ms[k]
        dA = None
        if sensitivities:
            dA = np.zeros((self.st.size, n2, n2))
            for k, (sel, dM) in enumerate(dMs):
                if sel.size:
                    dA[sel] = np.matmul(np.matmul(left[k], dM), right[k])
        if not disturbances:
            return lp.reduce(A), None if dA is None else lp.reduce(dA), None, None
        B, dB = self._inputs(lp, phases, orbit, Ms, dMs, left, A, dA, ends)
        keep = lp.keep
        return (lp.reduce(A), None if dA is None else lp.reduce(dA), B[keep],
                None if dB is None else dB[:, keep])

    def disturbance_names(self, lp=None):
        """The map's disturbance inputs, in the order of the columns of ``B``: ``push_forward``
        and ``push_lateral`` (a base impulse of :data:`PUSH_UNIT` N s in the world x or y
        direction at the section, on the base's centre of mass, the stance feet holding), then
        ``ground:<domain>`` for each domain that ends on a touchdown (a ground
        :data:`GROUND_UNIT` m higher under that foot at that touchdown; a zero column on a
        piece where that domain's time rule ends it).  Contact friction enters no input: the
        stance constraints are bilateral, so the map does not depend on the ground's mu."""
        lp = lp or self.model(np.zeros(self.st.size), rules={})
        names = ["push_forward", "push_lateral"]
        for d, edge in ((d, lp.cycle.edge_from(d.name)) for d in lp.cycle.domains):
            if lp.switching == "contact" and edge.strike:
                names.append(f"ground:{d.name}")
        return names

    def push_direction(self, x0, axis):
        """The state change of a unit world-frame impulse on the base's centre of mass at
        ``x0`` (the start of the first domain), the stance feet held by their impulses: ``[0;
        P_c M^-1 J_c^T e]`` (the plastic impact's projector ``P_c``, :meth:`Robot.impact`)."""
        rb, n = self.robot, self.robot.nq
        q = np.asarray(x0[:n], float)
        Jc = rb.base_com_jacobian(q)
        e = np.zeros(3)
        e[axis] = 1.0
        v = np.linalg.solve(rb.mass_matrix(q), Jc.T @ e)
        stance = list(self.g.cycle.domains[0].stance)
        dv = rb.impact(q, v, stance)[0] if stance else v
        return np.concatenate([np.zeros(n), np.asarray(dv, float)])

    def _inputs(self, lp, phases, orbit, Ms, dMs, left, A, dA, ends):
        """``(B, dB)`` in full coordinates (rows; :meth:`disturbance_names` the columns);
        ``ends`` the rule ending each domain on this piece ("guard" or "time").

        A push at the section enters as a state change ``e``: ``B = A e``, ``dB = dA e``.  A
        ground ``h`` higher at the touchdown that ends domain ``k`` makes the guard ``g - h``
        fire ``dtau = h / (dg . f-)`` later (earlier: ``dg . f- < 0``), so the state after the
        reset moves by ``D f- h / (dg . f-)`` (the next domain's clock starts at its reset),
        and the later domains carry it: ``B = L_k D f- / (dg . f-)``.  On the recorded orbit
        ``f-``, ``D`` and ``dg`` do not depend on ``xi``, so ``dB = sum_{j > k} L_j dM_j (M_{j-1}
        ... M_{k+1}) b``."""
        n2 = 2 * self.robot.nq
        x0 = orbit.phases[0].x_start
        cols = [PUSH_UNIT * self.push_direction(x0, 0), PUSH_UNIT * self.push_direction(x0, 1)]
        B_cols = [A @ e for e in cols]
        dB_cols = [None if dA is None else dA @ e for e in cols]
        for k, (ph, pf) in enumerate(zip(phases, orbit.phases)):
            edge = lp.cycle.edge_from(lp.cycle.domains[k].name)
            if not (lp.switching == "contact" and edge.strike):
                continue
            if ends[k] == "time":  # the time rule ends it: the touchdown's height moves nothing
                b = np.zeros(n2)
            else:
                fm, dg, _gs = lp.guard_terms(k, pf)
                D = np.asarray(ph.dreset(np.asarray(pf.x_minus, float)), float).reshape(n2, n2)
                b = GROUND_UNIT * (D @ fm) / float(dg @ fm)
            B_cols.append(left[k] @ b)
            if dA is None:
                dB_cols.append(None)
                continue
            dcol = np.zeros((self.st.size, n2))
            v = b
            for j in range(k + 1, len(Ms)):
                sel, dM = dMs[j]
                if sel.size:
                    dcol[sel] = (left[j] @ (dM @ v).T).T
                v = Ms[j] @ v
            dB_cols.append(dcol)
        B = np.stack(B_cols, axis=1)
        dB = None if dA is None else np.stack(dB_cols, axis=2)
        return B, dB

    def _phi_psi(self, lp, k, ph, pf, sel, panels=QUAD_PANELS):
        """``(Phi_k, Psi_k)``: the domain's transition matrix and ``dPhi_k/dxi`` for the
        parameters ``sel`` (None if empty): ``int_0^T Phi(T, s) dJ/dxi(s) Phi(s, 0) ds`` by
        composite Gauss-Legendre quadrature (5 nodes per panel; the panels are the steps of
        both integrations and ``panels`` uniform ones),
        ``Phi(s)`` from the dense variational integration and ``Phi(T, s)`` from the adjoint
        integrated backward;
        ``dJ/dxi`` is the rank-one ``[0; w_j] [-Kp_j e_c^T, -Kd_j e_c^T]`` of
        :meth:`dJ_dxi`."""
        n = self.robot.nq
        n2 = 2 * n
        gl_x, gl_w = np.polynomial.legendre.leggauss(5)

        def rhs(s, z):
            return (np.asarray(ph.dfdx(s, pf.dense(s)), float).reshape(n2, n2)
                    @ z.reshape(n2, n2)).reshape(-1)

        z = np.eye(n2).reshape(-1)
        segments = [(s0, s1) for s0, s1 in pf.segments if s1 > s0]
        forward = []
        for s0, s1 in segments:
            sol = hf._solve(rhs, s0, s1, z, "DOP853", BMI_RTOL, BMI_RTOL, dense=bool(sel.size))
            forward.append(sol)
            z = sol.y[:, -1]
        phi_end = z.reshape(n2, n2)
        if not sel.size:
            return phi_end, None
        # Phi(T, s) by the adjoint Lambda' = -Lambda J backward from Lambda(T) = I (stable:
        # Phi(T) Phi(s)^-1 is not, the PD's fast modes make Phi(s) nearly singular)

        def adjoint(s, z):
            return -(z.reshape(n2, n2) @ np.asarray(ph.dfdx(s, pf.dense(s)), float)
                     .reshape(n2, n2)).reshape(-1)

        backward = [None] * len(segments)
        z = np.eye(n2).reshape(-1)
        for i in range(len(segments) - 1, -1, -1):
            s0, s1 = segments[i]
            backward[i] = hf._solve(adjoint, s1, s0, z, "DOP853", BMI_RTOL, BMI_RTOL, dense=True)
            z = backward[i].y[:, -1]
        # the panels: both integrations' steps (the fast modes' boundary layers, near the start
        # forward and near the end backward, are where they are small), 5 nodes each
        nodes, weights, phis, backs = [], [], [], []
        for (s0, s1), fw, bw in zip(segments, forward, backward):
            edges = np.unique(np.concatenate([fw.t, bw.t, np.linspace(s0, s1, panels + 1)]))
            for a, b in zip(edges[:-1], edges[1:]):
                for xg, wg in zip(gl_x, gl_w):
                    si = 0.5 * (a + b) + 0.5 * (b - a) * xg
                    nodes.append(si), weights.append(0.5 * (b - a) * wg)
                    phis.append(fw.sol(si).reshape(n2, n2))
                    backs.append(bw.sol(si).reshape(n2, n2)[:, n:])
        st, law = self.st, lp.law
        psi = np.zeros((sel.size, n2, n2))
        rows, cols = st.joint[sel].astype(int), st.col[sel].astype(int)
        for si, wi, phi, back in zip(nodes, weights, phis, backs):
            resp, free = self._torque_response(lp, k, si, np.asarray(pf.dense(si), float))
            a = back @ resp[:n]  # (2n, nu): the response at T to a unit torque of motor j at s
            for i, (r, c) in enumerate(zip(rows, cols)):
                if free[r]:
                    b = -law.kp[r] * phi[c] - law.kd[r] * phi[n + c]
                    psi[i] += wi * np.outer(a[:, r], b)
        return phi_end, psi


def stabilize_vcff(g, robot, an, *, target=0.9, max_iter=20, log=None, radius0=0.5,
                   robust=None, robust_iter=3, bmi_options=None, least=True, choose=None):
    """The BMI for ``vc+ff`` from the nominal analysis ``an`` (:func:`analyze` with
    ``law="vc+ff"``): record the orbit, run the BMI on ``xi``, rebuild the file's controller at
    the result and find its own fixed point and spectrum (the certificate is for the file as
    written).  ``robust`` (input families of :data:`ROBUST_INPUTS`): once the rate is below
    ``target``, lower the l2 gain bound from those inputs to the section state at that rate
    (:func:`~quadhzd.stability.core.bmi.robust_stabilize`, ``robust_iter`` iterations), and
    compute the written controller's gain from its own fixed point.  Otherwise, with
    ``choose(candidates) -> index`` (the physics check of :func:`~quadhzd.stability.synthesis.
    choose_by_physics`) and ``least``, the BMI's parameters are shrunk towards the smallest
    that keep the rate below ``target`` (:func:`~quadhzd.stability.core.bmi.least_feedback`),
    and ``choose`` picks the controller to write among the certified ones on that path (the
    BMI's result and every accepted step, each a ``dict(xi, rate, norm, gait)``, ``gait`` the
    file :func:`law_gait` writes for it).  The BMI descends the rate as far as its steps carry
    it, and which of those controllers transfers is for an engine to say: on the Vision 60 trot
    the BMI's |xi| of 1.42 falls in MuJoCo and the least (0.81) walks, on the amble the BMI's
    survives more.  Without ``choose`` the BMI's result is written: the least is not safe on
    the linear rate alone (the amble's least, |xi| 0.81 at rate 0.867, unloads a stance foot in
    the rigid closed loop after a 0.1 % push).  Returns ``dict(gait,
    analysis, xi, bmi, rho_recorded, times, robust, gain_written, inputs, least, candidates,
    chosen)``; ``gait`` None when the BMI fails."""
    say = log or (lambda _m: None)
    times = {}
    t = time.perf_counter()
    orbit = record_orbit(an.model, an.x_star)
    sens = LawSensitivity(g, robot, orbit, an.x_star)
    st = sens.st
    # near a corner of the switching rules: every piece of the map, one Lyapunov function
    pieces = [{}] + [pc["override"] for pc in an.pieces]
    times["record"] = time.perf_counter() - t
    _, phases0 = sens.phases(np.zeros(st.size))
    r0 = float(np.linalg.norm(hf.return_map(phases0, an.x_star, rtol=RTOL, atol=RTOL)
                              - an.x_star))
    say(f"[{LAW}] the controller on its recorded orbit: {st.size} parameters (pitch and roll "
        f"in the outputs of the active motors); |P(x*) - x*| = {r0:.2e} on the recording"
        + (f"; {len(pieces)} pieces of the map near its corners" if len(pieces) > 1 else ""))
    sens_t, jac_t = [], []

    one = len(pieces) == 1  # a smooth map: the BMI's single-map form

    def evaluate(xi):
        t0 = time.perf_counter()
        A, dA, _, _ = sens.evaluate_pieces(xi, pieces, True)
        sens_t.append(time.perf_counter() - t0)
        return (A[0], dA[0]) if one else (A, dA)

    def evaluate_jacobian(xi):
        t0 = time.perf_counter()
        A = sens.evaluate_pieces(xi, pieces, False)[0]
        jac_t.append(time.perf_counter() - t0)
        return A[0] if one else A

    opts = dict(radius0=radius0, solver="auto")
    opts.update(bmi_options or {})
    t = time.perf_counter()
    res = bmi_stabilize(evaluate, np.zeros(st.size), target=target, max_iter=max_iter,
                        evaluate_jacobian=evaluate_jacobian, log=say, **opts)
    times["bmi"] = time.perf_counter() - t
    times["sensitivity_each"] = float(np.mean(sens_t)) if sens_t else 0.0
    times["jacobian_each"] = float(np.mean(jac_t)) if jac_t else 0.0
    out = dict(gait=None, analysis=None, xi=res.xi, bmi=res, rho_recorded=res.rho, times=times,
               residual_recorded=r0, robust=None, least=None)
    if not res.success:
        return out
    xi = res.xi
    if least and choose is not None and not robust and res.iterations > 0:
        t = time.perf_counter()
        lf = least_feedback(evaluate, res.xi, target, evaluate_jacobian=evaluate_jacobian,
                            solver=opts["solver"], log=say)
        times["least"] = time.perf_counter() - t
        out["least"] = lf
        cands = [dict(xi=x, rate=float(r), norm=float(np.linalg.norm(x)),
                     gait=law_gait(g, robot, orbit, st, x, x_star=an.x_star))
                 for x, r in zip(lf.xi_history, lf.rate_history)]
        k = 0
        if len(cands) > 1:
            t = time.perf_counter()
            k = int(choose(cands))
            times["choose"] = time.perf_counter() - t
        xi = cands[k]["xi"]
        out.update(xi=xi, rho_recorded=cands[k]["rate"], chosen=k)
        out["candidates"] = [{k_: c[k_] for k_ in ("rate", "norm")} for c in cands]
    if robust:
        t = time.perf_counter()
        names = sens.disturbance_names()
        cols = input_columns(names, robust)
        say(f"[{LAW}] robust: the l2 gain from {', '.join(names[c] for c in cols)} (units "
            f"{PUSH_UNIT:g} N s, {100 * GROUND_UNIT:g} cm) to the section state, at rate "
            f"{target:g} with one Lyapunov function for every piece")

        def evaluate_robust(x, sensitivities):
            A, dA, B, dB = sens.evaluate_pieces(x, pieces, sensitivities, True)
            return A, dA, B[..., cols], None if dB is None else dB[..., cols]
        rob = robust_stabilize(evaluate_robust, res.xi, target, max_iter=robust_iter,
                               radius0=radius0, log=say)
        times["robust"] = time.perf_counter() - t
        out.update(robust=rob, xi=rob.xi, inputs=[names[c] for c in cols])
        xi = rob.xi
    # the certificate: the written controller's own fixed point and spectrum
    t = time.perf_counter()
    gx = law_gait(g, robot, orbit, st, xi)
    lp = sens.model(xi)
    phases = lp.phases()
    fp = _fixed_point(gx, phases, an.x_star, LAW_TOL, 8, rtol=LAW_RTOL, law=LAW)
    lin = _linearize(gx, phases, fp.x, RTOL)
    times["fixed_point"] = time.perf_counter() - t
    an_x = _analysis(lp, an.x_star, fp, lin, {"fixed_point": times["fixed_point"]},
                     controller="stabilized", law=LAW, switching=lp.branches(lin.orbit))
    _add_pieces(an_x, lin)
    times["certificate"] = time.perf_counter() - t
    say(f"[{LAW}] the written controller: fixed point {fp.history[0]:.2e} -> {fp.residual:.2e} "
        f"in {fp.iterations} Newton step(s), spectral radius {an_x.rho:.5f}"
        + (f", {len(an_x.pieces) + 1} pieces with common rate {an_x.rate:.5f}"
           if an_x.pieces else "") + f" (BMI on the recording: {res.rho:.5f})")
    if robust:  # the gain of the file as written, from its own fixed point and pieces
        t = time.perf_counter()
        written = LawSensitivity(g, robot, orbit, fp.x, st=st)
        A_w, _, B_w, _ = written.evaluate_pieces(
            xi, [{}] + [pc["override"] for pc in an_x.pieces], False, True)
        gain, _P = gain_bound(A_w, B_w[..., cols], target)
        out["gain_written"] = gain
        times["robust_certificate"] = time.perf_counter() - t
        say(f"[{LAW}] the written controller: l2 gain bound {gain:.5g} at rate {target:g} "
            f"(input: {rob.gain_initial:.5g})")
    out.update(gait=law_gait(g, robot, orbit, st, xi, x_star=fp.x), analysis=an_x)
    return out


ROBUST_INPUTS = ("push", "ground")


def input_columns(names, families):
    """The columns of ``B`` (:meth:`LawSensitivity.disturbance_names` ``names``) of the input
    ``families`` ("push", "ground")."""
    bad = [f for f in families if f not in ROBUST_INPUTS]
    if bad:
        raise ValueError(f"disturbances: expected some of {', '.join(ROBUST_INPUTS)}, got "
                         f"{', '.join(bad)}")
    cols = [i for i, nm in enumerate(names) if nm.split("_")[0].split(":")[0] in families]
    if not cols:
        raise ValueError(f"disturbances: the map has no input of {', '.join(families)} "
                         f"(its inputs: {', '.join(names)})")
    return cols


__all__ = ["LawSensitivity", "law_gait", "output_matrix", "record_orbit", "stabilize_vcff",
           "structure"]
