"""The HZD gait NLP (paper eq. 7) over the domains of a half cycle, with named blocks.

Decision variables per domain v (P_v collocation points): q, dq, ddq (nq each), the torques of
the motors that act in v, the stance-foot forces lam (3 per stance foot), the Bezier
coefficients alpha_v of the active outputs (one copy per domain, closed loop only) and the
duration T_v (fixed or bounded); plus one impulse per impact edge.

Constraints (each block has a stable id ``<gait>/<domain>/<what>``):

* C1 ``dynamics``: D qdd + H - B_v u - J_v^T lam = 0 and J_v qdd + Jdot_v dq = 0 at every point
  (written with the recursive Newton-Euler function, D qdd + H = rnea(q, dq, qdd));
  ``defects``: the transcription's integration defects of x = (q, dq);
  ``outputs`` (closed loop): ydd + 2 eps yd + eps^2 y = 0 at every point, ``outputs_start``:
  y = yd = 0 at the domain start, with y = q_a - B_v(tau), so the trajectory solves the closed
  loop of the IO controller exactly (up to discretization).
* C2 ``continuity``/``impact``: lift-off identity; plastic impact D (dq+ - dq-) = J^T Lambda,
  J dq+ = 0 on the target's stance feet; ``periodic``: the first state equals the relabeled
  last state, except the forward position, which advances by speed * (half period): the target
  mean forward speed.
* C3 ``friction``: |lam_x|, |lam_y| <= mu/sqrt(2) lam_z (inner pyramid); lam_z >= 0, torque,
  joint, state bounds are variable bounds; ``clearance_<leg>``: swing feet above the ground at
  every point; ``apex_<leg>``: each swing foot at least ``clearance`` high at mid-swing; ``guard``: the
  striking foot at the ground, moving down, at the domain end; ``liftoff``: the lifting foot's
  normal force is 0 at the domain end.

The dynamics, clearance, apex and impact rows are :class:`~quadhzd.opt.structured.PointBlock` s
(one small function of the variables of one point, an impact's point reading two domains); the
solver's Jacobian and Hessian are assembled from their per-point
derivatives (:mod:`quadhzd.opt.structured`), compiled to C where possible (:mod:`.compiled`).

Stance-foot positions are pinned once, at the strike (the guard), and kept by the
acceleration-level constraint plus the impact's J dq+ = 0 — position constraints at every point
would be nearly redundant with the defects (see notes/MEASURED.md).
"""

from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np

from ..errors import CycleError, OptionsError
from ..hybrid import foot_intervals, gait_defaults, mirror_feet
from ..model.bezier import basis_matrix, fit_bezier
from ..model.contact import stance_rows
from ..model.idents import casadi_name
from ..model.robot import FOOT_ROWS, LEGS
from .builder import Builder
from .options import ProblemOptions
from .seed import seed_trajectory
from .structured import PointBlock, StructuredDerivatives
from .transcription import get_transcription


def bezier_matrices(taus, degree):
    """(P, M+1) bases of B, dB/dtau, d2B/dtau2 at the given phases."""
    return tuple(basis_matrix(taus, degree, order) for order in (0, 1, 2))


def swing_phases(cycle, durations, taus_per_domain):
    """Swing phase sigma in [0, 1] (0 at lift-off, 1 at strike) of every swing foot at every point.

    Returns {(domain index, point index, foot): (sigma, window)}.  Windows are found on the full
    cycle (the half cycle and its mirror), so a swing that crosses the relabeling is handled;
    ``window`` identifies a swing up to the mirror symmetry (a swing of FL that continues as FR
    after the relabeling is one window).
    """
    half = float(np.sum(durations))
    t0s = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    windows, _ = foot_intervals(cycle, durations, stance=False, periods=(-1, 0, 1))
    out = {}
    for v, d in enumerate(cycle.domains):
        for k_pt, tau in enumerate(taus_per_domain[v]):
            t = t0s[v] + tau * durations[v]
            for foot in d.swing:
                leg = foot  # first half: physical labels are the cycle's labels
                for a, b in windows[leg]:
                    if a - 1e-12 <= t <= b + 1e-12 and b - a > 1e-12:
                        pair = tuple(sorted({foot, mirror_feet((foot,))[0]}))
                        window = (pair, round(a % half, 9))
                        out[(v, k_pt, foot)] = (float(np.clip((t - a) / (b - a), 0.0, 1.0)), window)
                        break
    return out


def collocation(cycle, options):
    """(nodes per domain, transcription, collocation phases per domain) of ``options`` on ``cycle``."""
    nodes = options.nodes
    nodes = [int(nodes)] * len(cycle.domains) if isinstance(nodes, (int, np.integer)) else list(nodes)
    if len(nodes) != len(cycle.domains):
        raise OptionsError("nodes", f"nodes: expected one count per domain of {cycle.name} "
                           f"({len(cycle.domains)}), got {len(nodes)}")
    tr = get_transcription(options.transcription)
    return nodes, tr, [tr.taus(n) for n in nodes]


def _check_outputs(robot, cycle, domain):
    """The closed loop's outputs (one per acting motor) must not over-determine the motion: the
    stance feet leave nq - 3k degrees of freedom, and more outputs than that ask the Bezier
    polynomials to equal the joints' inverse kinematics of the base motion, which Ipopt can
    only approach (a four-foot stance with every motor on stalled near 1e-6 violation)."""
    m, dof = int(domain.motor_mask().sum()), robot.nq - 3 * len(domain.stance)
    if m > dof:
        raise CycleError(f"cycle {cycle.name}: domain {domain.name}: {m} motors act but its "
                         f"{len(domain.stance)} stance feet leave {dof} degrees of freedom, so the "
                         f"closed-loop outputs over-determine the motion; turn at least {m - dof} "
                         "motors off (the domain's motors mask)")


class GaitProblem:
    """The NLP for one robot, one cycle and one set of options (built on construction)."""

    def __init__(self, robot, cycle, options: ProblemOptions | None = None, warm=None,
                 seed="sketch"):
        """``warm``: the initial guess per domain (see :func:`quadhzd.opt.solve.warm_start_from_gait`);
        else the built-in ``seed`` (:func:`quadhzd.opt.seed.seed_trajectory`: ``"sketch"`` or
        ``"stand"``)."""
        self.robot, self.cycle = robot, cycle
        opt = options if options is not None else ProblemOptions()
        if not isinstance(opt, ProblemOptions):
            raise TypeError(f"options: expected a ProblemOptions, got {type(opt).__name__}")
        self.options, self.seed = opt, seed
        dur_default, speed_default = gait_defaults(cycle)
        self.durations0 = np.asarray(opt.durations if opt.durations is not None else dur_default, float)
        if self.durations0.shape != (len(cycle.domains),):
            raise OptionsError("durations", f"durations: expected {len(cycle.domains)} values (one "
                               f"per domain of {cycle.name}), got {len(self.durations0)}")
        self.speed = float(opt.speed if opt.speed is not None else speed_default)
        self.nodes, self.tr, self.taus = collocation(cycle, opt)
        self.weights = [self.tr.weights(n) for n in self.nodes]
        self.torque_limit = (robot.effort_limit if opt.torque_limit is None
                             else np.full(robot.nu, float(opt.torque_limit)))
        if opt.closed_loop:
            for d in cycle.domains:
                _check_outputs(robot, cycle, d)
        self._build(warm)

    # ------------------------------------------------------------------ per-point functions
    def _point_functions(self, domain):
        robot, f = self.robot, self.robot.functions
        n = robot.nq
        rows = stance_rows(domain.stance).tolist()
        mask = domain.motor_mask()
        q, dq, ddq = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("ddq", n)
        u = ca.SX.sym("u", int(mask.sum()))
        lam = ca.SX.sym("lam", len(rows))
        forces = ca.SX.zeros(FOOT_ROWS)
        for i, row in enumerate(rows):
            forces[row] = lam[i]
        tau_net, acc = f["contact_dynamics"](q, dq, ddq, forces)
        bu = ca.SX.zeros(n)
        act = robot.actuated[mask]
        for i, iq in enumerate(act):
            bu[int(iq)] = u[i]
        res = tau_net - bu
        acc = acc[rows] if rows else ca.SX.zeros(0)
        dyn = ca.Function(casadi_name("dyn", domain.name), [q, dq, ddq, u, lam], [ca.vertcat(res, acc)],
                          ["q", "dq", "ddq", "u", "lam"], ["residual"])
        return dyn

    def _gather(self, names, P):
        """The raw variables ``names`` of one domain at each of its P points, for a point
        function: (W, index, w, parts).  W (MX, nw x P) and index (positions in x) hold them
        point by point as stored in x (scaled; ``alpha`` and ``T`` are shared by every point);
        w is the SX symbol of one column, parts its pieces by name, unscaled."""
        b = self.b
        all_scales = np.concatenate(b.scale)
        raws, index, scales = [], [], []
        for nm in names:
            sym, idx = b.raw[nm]
            sc = all_scales[idx]
            if nm.endswith(("/alpha", "/T")):  # shared by every point of the domain
                sym, idx, sc = ca.vec(sym), idx.ravel(order="F")[:, None], sc.ravel(order="F")[:, None]
                sym, idx = ca.repmat(sym, 1, P), np.repeat(idx, P, axis=1)
            raws.append(sym)
            index.append(idx)
            scales.append(sc[:, 0])
        index = np.vstack(index)
        w = ca.SX.sym("w", index.shape[0])
        parts = ca.vertsplit(w * ca.DM(np.concatenate(scales)), np.cumsum([0] + [r.shape[0] for r in raws]).tolist())
        return ca.vertcat(*raws), index, w, parts

    @staticmethod
    def _content_named(kind, tag, w, c, res):
        """The point function (w, c) -> res named ``{kind}_{tag}_{hash of its graph}``: equal
        domains share one function (and one compiled library)."""
        fun = ca.Function(kind, [w, c], [res], ["w", "c"], ["r"])
        digest = hashlib.sha256(fun.serialize().encode()).hexdigest()[:12]
        return ca.Function(f"{kind}_{tag}_{digest}", [w, c], [res], ["w", "c"], ["r"])

    def _joints(self, free, act, fr, ac):
        """The full joint vector from the free joints' values and the actuated ones'."""
        out = ca.SX.zeros(self.robot.nq)
        for j, i in enumerate(free):
            out[i] = fr[j]
        for j, i in enumerate(act):
            out[i] = ac[j]
        return out

    def _lift(self, v, keys, extra=()):
        """The inputs of a point function of domain v: the full joint vectors ``keys`` (of "q",
        "dq", "ddq") at one point from the raw variables (in the exact closed loop the actuated
        joints are the Bezier outputs, evaluated inside the point function) and the raw
        variables ``extra`` (e.g. "u", "lam").

        Returns (W, index, w, c, C, joints, extras): W, index and w as :meth:`_gather` (w =
        (the keys' free joints, extras[, alpha][, T])), c the SX constants of one point
        (B(tau), B'(tau), B''(tau) for the keys[, the fixed duration]) and C their values at
        every point (nc x P), joints {key: SX joint vector}, extras the SX extra variables."""
        b, opt = self.b, self.options
        domain = self.cycle.domains[v]
        pre = f"{self.cycle.name}/{domain.name}"
        act, free, exact = self._free(domain)
        P = len(self.taus[v])
        orders = [{"q": 0, "dq": 1, "ddq": 2}[k] for k in keys]
        var_T = f"{pre}/T" in b.raw and max(orders) > 0
        names = [f"{pre}/{k}" for k in (*keys, *extra)]
        if exact:
            names.append(f"{pre}/alpha")
            if var_T:
                names.append(f"{pre}/T")
        W, index, w, parts = self._gather(names, P)
        joints = dict(zip(keys, parts[:len(keys)]))
        extras = parts[len(keys):len(keys) + len(extra)]
        if not exact:
            return W, index, w, ca.SX.sym("c", 0), np.zeros((0, P)), joints, extras
        deg = opt.degree
        alpha = ca.reshape(parts[len(keys) + len(extra)], len(act), deg + 1)
        need_T = max(orders) > 0 and not var_T
        c = ca.SX.sym("c", len(keys) * (deg + 1) + (1 if need_T else 0))
        T = parts[-1] if var_T else c[-1]
        basis = bezier_matrices(self.taus[v], deg)
        consts = []
        for j, (key, order) in enumerate(zip(keys, orders)):
            out = ca.mtimes(alpha, c[j * (deg + 1):(j + 1) * (deg + 1)])
            out = out / T if order == 1 else out / T**2 if order == 2 else out
            joints[key] = self._joints(free, act, joints[key], out)
            consts.append(basis[order].T)
        if need_T:
            consts.append(np.full((1, P), float(self.durations0[v])))
        return W, index, w, c, np.vstack(consts), joints, extras

    def _dynamics_block(self, v, mg):
        """The dynamics rows of domain v as a :class:`PointBlock` over the raw variables:
        w = (q_free, dq_free, ddq_free, u, lam[, alpha][, T]) at one point, as stored in x
        (scaled); c = (B(tau), B'(tau), B''(tau)[, T]) there (see :meth:`_lift`)."""
        n = self.robot.nq
        domain = self.cycle.domains[v]
        exact = self._free(domain)[2]
        W, index, w, c, C, joints, (u, lam) = self._lift(v, ("q", "dq", "ddq"), ("u", "lam"))
        q, dq, ddq = joints["q"], joints["dq"], joints["ddq"]
        dyn = self._point_functions(domain)
        res = dyn(q, dq, ddq, u, lam) / (mg / 10)
        fun = self._content_named("dyn", "exact" if exact else "free", w, c, res)
        # the same rows as (w, c) -> z = (q, dq, ddq, u, lam) -> r: the Hessian is taken in z
        lift = ca.Function("lift", [w, c], [ca.vertcat(q, dq, ddq, u, lam)])
        z = ca.SX.sym("z", lift.size1_out(0))
        zs = ca.vertsplit(z, np.cumsum([0, n, n, n, u.shape[0], lam.shape[0]]).tolist())
        inner = ca.Function("inner", [z], [dyn(*zs) / (mg / 10)])
        name = f"{self.cycle.name}/{domain.name}/dynamics"
        block = PointBlock(name, fun, index, C, parts=(lift, inner))
        return block, fun.map(index.shape[1])(W, ca.DM(C))

    def _foot_height_block(self, v, leg, name, points):
        """Rows z_leg(q) at the given points of domain v as a :class:`PointBlock` (the swing
        clearance and the apex).  w = (q_free[, alpha]) at one point, c = B(tau) there; the
        Hessian is taken in q (the chain rule through the Bezier outputs, as for the dynamics):
        differentiating the rows as part of the whole NLP cost 0.3 s of the trot's setup."""
        W, index, w, c, C, joints, _ = self._lift(v, ("q",))
        i = LEGS.index(leg)
        qs = ca.SX.sym("q", self.robot.nq)
        inner = ca.Function("inner", [qs], [self.feet_fun(qs)[i]])
        lift = ca.Function("lift", [w, c], [joints["q"]])
        fun = self._content_named("foot_z", leg, w, c, inner(joints["q"]))
        points = list(points)
        block = PointBlock(name, fun, index[:, points], C[:, points], parts=(lift, inner))
        return block, fun.map(len(points))(W[:, points], ca.DM(C[:, points]))

    def _impact_rows(self, q, dq_minus, dq_plus, lam, stance_rows_):
        """The plastic impact's rows, M(q) (dq+ - dq-) - J' Lambda and J dq+, J the rows
        ``stance_rows_`` of the foot Jacobian (SX or MX)."""
        f, zero = self.robot.functions, ca.DM.zeros(self.robot.nq)
        jac = f["foot_jacobian"](q)[stance_rows_, :]
        d_dv = f["inverse_dynamics"](q, zero, dq_plus - dq_minus) - f["inverse_dynamics"](q, zero, zero)
        return ca.vertcat(d_dv - ca.mtimes(jac.T, lam), ca.mtimes(jac, dq_plus))

    def _impact_block(self, v, w_dom, name, stance_rows_, relabel):
        """The plastic impact at the strike ending domain v, into domain w_dom, as a
        :class:`PointBlock` of one point: M(q-) (dq+ - dq-) = J' Lambda and J dq+ = 0, with q-,
        dq- domain v's last point, dq+ (relabeled) domain w_dom's first and Lambda the impulse;
        the Hessian is taken in (q-, dq-, dq+, Lambda) (0.24 s of the trot's setup inside the
        whole NLP).  Returns None when the two domains are one (w could hold a variable twice:
        alpha or T); the caller then writes the rows as before."""
        if v == w_dom:
            return None
        n, mir = self.robot.nq, self.robot.mirror
        Ws, Is, ws, cs, Cs, js, _ = self._lift(v, ("q", "dq"))
        Wd, Id, wd, cd, Cd, jd, _ = self._lift(w_dom, ("dq",))
        Wi, Ii, wi, (imp,) = self._gather([f"{name.rsplit('/', 1)[0]}/impulse"], 1)
        w, c = ca.vertcat(ws, wd, wi), ca.vertcat(cs, cd)
        k = len(stance_rows_)
        z = ca.SX.sym("z", 3 * n + k)
        q, dq_minus, dq_next, lam = ca.vertsplit(z, [0, n, 2 * n, 3 * n, 3 * n + k])
        dq_plus = mir.q(dq_next) if relabel else dq_next
        inner = ca.Function("inner", [z], [self._impact_rows(q, dq_minus, dq_plus, lam, stance_rows_)])
        last = Is.shape[1] - 1
        # one point: its Bezier values are constants of the function, so that the coefficients
        # they zero out (B(1) reads the last one only) are not structural nonzeros of the KKT
        # matrix (as inputs c they were: 3,000 more Hessian entries for the trot)
        values = ca.DM(np.concatenate([Cs[:, last], Cd[:, 0]]))
        z_w = ca.Function("z", [w, c], [ca.vertcat(js["q"], js["dq"], jd["dq"], imp)])(w, values)
        c = ca.SX.sym("c", 0)
        lift = ca.Function("lift", [w, c], [z_w])
        fun = self._content_named("impact", "relabel" if relabel else "plain", w, c, inner(z_w))
        index = np.concatenate([Is[:, last], Id[:, 0], Ii[:, 0]])[:, None]
        W = ca.vertcat(Ws[:, last], Wd[:, 0], Wi)
        return PointBlock(name, fun, index, np.zeros((0, 1)), parts=(lift, inner)), fun(W, ca.DM(0, 1))

    def _feet_functions(self):
        f = self.robot.functions
        q = ca.SX.sym("q", self.robot.nq)
        return ca.Function("feet_z", [q], [f["foot_positions"](q)[2::3]], ["q"], ["z"])

    # ------------------------------------------------------------------ assembly
    def _build(self, warm):
        """The NLP, stage by stage (the order of variables and rows is the NLP's)."""
        robot, cycle = self.robot, self.cycle
        self.b = Builder()
        mg = robot.mass * 9.81
        self._seed = warm if warm is not None else self.seed_guess(self.speed)
        self.feet_fun = self._feet_functions()
        bounds = self._state_bounds()
        self.vars, cost = [], 0
        for v, domain in enumerate(cycle.domains):  # variables, dynamics, friction, cost
            cost = cost + self._domain_stage(v, domain, bounds, mg)
        phases = swing_phases(cycle, self.durations0, self.taus)
        for v, domain in enumerate(cycle.domains):  # swing clearance, guards, lift-off
            self._swing_stage(v, domain, phases, mg)
        self._apex_stage(phases)
        # the target speed is a fixed variable (lb = ub): Ipopt treats it as a parameter, and a
        # solver built once solves the problem at any speed (:meth:`retarget`)
        self._speed_name = f"{cycle.name}/speed"
        self.speed_var = self.b.var(self._speed_name, (1, 1), self.speed, self.speed, self.speed)
        self._x0 = None  # None: the builder's initial point
        self._edges(self.b, mg)  # impacts, lift-offs, periodicity
        self.t_half = sum(V["T"] for V in self.vars)
        self.b.con(f"{cycle.name}/start", self.vars[0]["q"][0, 0])  # x0 = 0 (translation invariance)
        self.cost_expr = cost
        self.x = ca.vertcat(*self.b.syms)
        self.g = ca.vertcat(*self.b.g)
        self.f = cost / (mg**2 * 1e-2)

    def _state_bounds(self):
        """(q lower, q upper, |dq| bound): URDF limits with the margins, the posture range, the
        body's height range, tilt and position box."""
        robot, opt = self.robot, self.options
        lo_q, hi_q = robot.q_lower.copy(), robot.q_upper.copy()
        fin = np.isfinite(lo_q[6:]) & np.isfinite(hi_q[6:]) & (hi_q[6:] - lo_q[6:] > 4 * opt.joint_margin)
        lo_q[6:][fin] += opt.joint_margin
        hi_q[6:][fin] -= opt.joint_margin
        if opt.posture_range is not None:  # stay on the standing pose's IK branch
            lo_q[6:] = np.maximum(lo_q[6:], robot.q_nominal[6:] - opt.posture_range)
            hi_q[6:] = np.minimum(hi_q[6:], robot.q_nominal[6:] + opt.posture_range)
        h = robot.standing_height
        lo_q[2], hi_q[2] = opt.height_range[0] * h, opt.height_range[1] * h
        lo_q[3:6], hi_q[3:6] = -opt.max_tilt, opt.max_tilt
        lo_q[0], hi_q[0] = -10.0, 10.0
        lo_q[1], hi_q[1] = -1.0, 1.0
        vel = np.minimum(robot.velocity_limit, 1e3)
        vel[:3], vel[3:6] = 3.0, 5.0
        return lo_q, hi_q, vel

    def _free(self, domain):
        """(the acting motors' joints, the joints that are decision variables, exact closed loop?)."""
        opt, n = self.options, self.robot.nq
        act = self.robot.actuated[domain.motor_mask()].tolist()
        exact = opt.closed_loop and opt.output_form == "exact"
        return act, [i for i in range(n) if not (exact and i in act)], exact

    def _lam_lower(self, v, domain, mg):
        """Lower bounds of domain v's stance forces: unilateral contact with a margin (stance feet
        carry at least min_normal_force * m g), except a foot that lifts at the end of the
        domain, whose bound ramps down to 0."""
        opt, P = self.options, len(self.taus[v])
        lam_lb = np.tile(np.array([-np.inf, -np.inf, opt.min_normal_force * mg])[:, None], (len(domain.stance), P))
        out_edge = self.cycle.edge_from(domain.name)
        lifting = out_edge.lift if not out_edge.strike else ()  # pure lift-off: unload smoothly
        for i, leg in enumerate(domain.stance):
            if leg in lifting:
                lam_lb[3 * i + 2] = opt.min_normal_force * mg * (1.0 - np.asarray(self.taus[v]))
        return lam_lb

    def _domain_initial(self, v, domain, s, lam_lb):
        """Initial values of domain v's variables (as :meth:`Builder.var` takes them) from the
        per-domain guess ``s`` (the seed or a warm start)."""
        robot, opt = self.robot, self.options
        mask = domain.motor_mask()
        _, free, _ = self._free(domain)
        out = {"q": s["q"][:, free].T, "dq": s["dq"][:, free].T,
               "ddq": np.clip(s["ddq"][:, free].T, -400, 400), "u": s["u"][:, mask].T}
        if opt.duration_range is not None:
            out["T"] = s.get("T", self.durations0[v])
        if opt.closed_loop:
            a_init = s.get("alpha")
            if a_init is None:
                a_init = fit_bezier(self.taus[v], s["q"][:, robot.actuated], opt.degree)
            out["alpha"] = np.asarray(a_init)[mask]
        lam_init = s["lam"].T if s["lam"].size else np.zeros((0, len(self.taus[v])))
        out["lam"] = np.maximum(lam_init, lam_lb + 1e-3) if lam_init.size else lam_init
        return out

    def _impulse_initial(self, v, target, guess):
        """The impulse of the strike at the end of domain v for the guess's pre-impact state."""
        g = guess[v]
        return self.robot.impact(g["q"][-1], g["dq"][-1], target.stance)[1]

    def seed_guess(self, speed):
        """The built-in seed (:func:`quadhzd.opt.seed.seed_trajectory`) at ``speed``, per domain."""
        return seed_trajectory(self.robot, self.cycle, self.durations0, speed, self.options.clearance,
                               self.taus, self.seed)

    def initial_point(self, guess):
        """The (scaled) initial point of the NLP for a per-domain guess (the seed's format, e.g.
        :func:`quadhzd.opt.solve.warm_start_from_gait`): the values :meth:`_build` starts from."""
        robot, cycle, b = self.robot, self.cycle, self.b
        mg = robot.mass * 9.81
        values = {}
        for v, domain in enumerate(cycle.domains):
            pre = f"{cycle.name}/{domain.name}"
            init = self._domain_initial(v, domain, guess[v], self._lam_lower(v, domain, mg))
            values.update({f"{pre}/{k}": val for k, val in init.items()})
            edge = cycle.edge_from(domain.name)
            if edge.strike:
                values[f"{cycle.name}/{domain.name}->{edge.target}/impulse"] = self._impulse_initial(
                    v, cycle.physical_target(edge), guess)
        values[self._speed_name] = self.speed
        return b.pack(values)

    def retarget(self, options, guess=None):
        """This NLP with ``options`` (that may differ from this problem's in the speed only) from
        another initial guess (None: the built-in seed at its speed), sharing every symbolic
        structure: the speed is a fixed variable, so the solver built for this problem solves
        the new one (only its bounds and initial point change)."""
        import copy
        from dataclasses import replace

        if replace(options, speed=None) != replace(self.options, speed=None):
            raise ValueError("retarget: the options may differ in the speed only")
        new = copy.copy(self)
        new.options = options
        new.speed = float(options.speed if options.speed is not None else gait_defaults(self.cycle)[1])
        new._seed = guess if guess is not None else new.seed_guess(new.speed)
        new._x0 = new.initial_point(new._seed)
        return new

    def _domain_stage(self, v, domain, bounds, mg):
        """Domain v's variables (T, alpha, q, dq, ddq, u, lam), its dynamics rows and defects,
        the output dynamics (``output_form="dynamics"``), friction; returns its cost term."""
        robot, cycle, opt, b = self.robot, self.cycle, self.options, self.b
        n = robot.nq
        lo_q, hi_q, vel = bounds
        seed, gname = self._seed, cycle.name
        P = len(self.taus[v])
        mask = domain.motor_mask()
        m = int(mask.sum())
        k = 3 * len(domain.stance)
        s = seed[v]
        pre = f"{gname}/{domain.name}"
        act, free, exact = self._free(domain)
        lam_lb = self._lam_lower(v, domain, mg)
        init = self._domain_initial(v, domain, s, lam_lb)
        if opt.duration_range is None:
            T = ca.DM(self.durations0[v])
        else:
            lo, hi = opt.duration_range
            T = b.var(f"{pre}/T", (1, 1), lo * self.durations0[v], hi * self.durations0[v], init["T"], scale=0.1)
        alpha = None
        if opt.closed_loop:
            alpha = b.var(f"{pre}/alpha", (m, opt.degree + 1), -2 * np.pi, 2 * np.pi, init["alpha"])
            b0, b1, b2 = bezier_matrices(self.taus[v], opt.degree)
            bq = ca.mtimes(alpha, b0.T)
            bdq = ca.mtimes(alpha, b1.T) / T
            bddq = ca.mtimes(alpha, b2.T) / T**2
        Qf = b.var(f"{pre}/q", (len(free), P), lo_q[free], hi_q[free], init["q"])
        DQf = b.var(f"{pre}/dq", (len(free), P), -vel[free], vel[free], init["dq"])
        DDQf = b.var(f"{pre}/ddq", (len(free), P), -500.0, 500.0, init["ddq"], scale=10.0)
        if exact:
            # the actuated joints ARE the Bezier outputs: y = 0 identically (the exact closed
            # loop), substituted: as variables tied to alpha by equalities they converge far worse
            where = {i: ("f", free.index(i)) if i in free else ("a", act.index(i)) for i in range(n)}

            def interleave(fr, ac, where=where):
                return ca.vertcat(*[fr[j, :] if kind == "f" else ac[j, :] for kind, j in
                                    (where[i] for i in range(n))])
            Q, DQ, DDQ = interleave(Qf, bq), interleave(DQf, bdq), interleave(DDQf, bddq)
            lim_lo, lim_hi = lo_q[act], hi_q[act]
            fin = np.isfinite(lim_lo) & np.isfinite(lim_hi) & (lim_hi - lim_lo < 100)
            if fin.any():
                idx = np.flatnonzero(fin).tolist()
                b.con(f"{pre}/joint_limits", bq[idx, :], np.tile(lim_lo[fin], P), np.tile(lim_hi[fin], P))
            b.con(f"{pre}/joint_velocity", bdq / ca.DM(vel[act]), -1.0, 1.0)
        else:
            Q, DQ, DDQ = Qf, DQf, DDQf
        U = b.var(f"{pre}/u", (m, P), -self.torque_limit[mask], self.torque_limit[mask], init["u"], scale=10.0)
        L = b.var(f"{pre}/lam", (k, P), lam_lb, np.inf, init["lam"], scale=mg / 4)
        self.vars.append({"q": Q, "dq": DQ, "ddq": DDQ, "u": U, "lam": L, "T": T, "alpha": alpha})
        # C1 dynamics at every point: one point function of the variables it reads
        b.point_con(*self._dynamics_block(v, mg))
        b.con(f"{pre}/defects", self.tr.defects(ca.vertcat(Qf, DQf), ca.vertcat(DQf, DDQf), T))
        if opt.closed_loop and not exact:  # the paper's literal form: output dynamics
            y = Q[act, :] - bq
            yd = DQ[act, :] - bdq
            ydd = DDQ[act, :] - bddq
            eps = opt.epsilon
            b.con(f"{pre}/outputs", (ydd + 2 * eps * yd + eps**2 * y) / eps**2)
            b.con(f"{pre}/outputs_start", ca.vertcat(y[:, 0], yd[:, 0] / eps))
        # C3 friction pyramid (inner), per stance foot and point
        if k:
            mu = opt.mu / np.sqrt(2.0)
            rows = []
            for i in range(len(domain.stance)):
                lx, ly, lz = L[3 * i, :], L[3 * i + 1, :], L[3 * i + 2, :]
                rows += [lx - mu * lz, -lx - mu * lz, ly - mu * lz, -ly - mu * lz]
            b.con(f"{pre}/friction", ca.vertcat(*rows) / (mg / 4), -np.inf, 0.0)
        # cost: integral of |u|^2 (the transcription's quadrature)
        w = ca.DM(self.weights[v]).T
        cost = T * ca.sum2(w * ca.sum1(U**2))
        if opt.velocity_weight:
            # a small regularization of the joint velocities: the torque cost alone leaves the
            # light swing legs nearly free (they then whirl through their whole range)
            cost = cost + opt.velocity_weight * T * ca.sum2(w * ca.sum1(DQ[6:, :] ** 2))
        return cost

    def _swing_stage(self, v, domain, phases, mg):
        """Domain v's swing-foot clearance, the strike guard (at the ground, moving down, a
        gentle touchdown) and the lift-off guard with its transversality."""
        cycle, opt, b, feet_fun = self.cycle, self.options, self.b, self.feet_fun
        gname = cycle.name
        V = self.vars[v]
        P = len(self.taus[v])
        pre = f"{gname}/{domain.name}"
        edge = cycle.edge_from(domain.name)
        z = feet_fun.map(P)(V["q"])
        for leg in domain.swing:
            points, lows = [], []
            for k_pt in range(P):
                sigma = phases.get((v, k_pt, leg), (None, None))[0]
                if sigma is None or sigma <= 1e-9 or sigma >= 1 - 1e-9:
                    continue  # the lift-off and strike points are pinned elsewhere
                points.append(k_pt)
                lows.append(0.5 * opt.clearance * np.sin(np.pi * sigma))
            if points:
                b.point_con(*self._foot_height_block(v, leg, f"{pre}/clearance_{leg}", points),
                            np.array(lows), np.inf)
        for leg in edge.strike:
            i = LEGS.index(leg)
            vel_foot = ca.mtimes(self.robot.functions["foot_jacobian"](V["q"][:, P - 1]), V["dq"][:, P - 1])
            vf = vel_foot[3 * i:3 * i + 3]
            vmax = opt.touchdown_speed
            # at the ground, moving down; and a gentle touchdown (impacts cost no torque, so an
            # unbounded strike velocity lets the optimizer brake the swing leg for free)
            b.con(f"{pre}/guard", ca.vertcat(z[i, P - 1], vf), [0.0, -vmax, -vmax, -vmax],
                  [0.0, vmax, vmax, -opt.strike_speed])
        if edge.lift and not edge.strike:
            idx = [3 * domain.stance.index(leg) + 2 for leg in edge.lift]
            b.con(f"{pre}/liftoff", V["lam"][idx, P - 1] / (mg / 4))
            if opt.liftoff_rate > 0:
                # transversality of the force guard: dN/dt(T-) <= -nu, by the one-sided
                # second-order difference on the last three (uniform) points
                dtau = float(self.taus[v][-1] - self.taus[v][-2])
                lam = V["lam"][idx, :]
                rate = (3 * lam[:, P - 1] - 4 * lam[:, P - 2] + lam[:, P - 3]) / (2 * dtau * V["T"])
                b.con(f"{pre}/liftoff_rate", rate / mg, -np.inf, -opt.liftoff_rate)

    def _apex_stage(self, phases):
        """Each swing window's point nearest mid-swing is at least ``clearance`` high."""
        cycle, opt, b = self.cycle, self.options, self.b
        gname = cycle.name
        best = {}
        for (v, k_pt, foot), (sigma, window) in phases.items():
            cand = (abs(sigma - 0.5), v, k_pt, foot)
            if window not in best or cand < best[window]:
                best[window] = cand
        best = {(v, k_pt, foot): None for _, v, k_pt, foot in best.values()}
        for (v, k_pt, foot) in sorted(best):
            name = f"{gname}/{cycle.domains[v].name}/apex_{foot}"
            b.point_con(*self._foot_height_block(v, foot, name, [k_pt]), opt.clearance, np.inf)

    def edge_terms(self, edge, q_end, dq_end, q_next, dq_next, advance, impulse=None):
        """The rows of ``edge`` by kind ({kind: expression}) for the full states at the end of its
        source (q_end, dq_end) and at the start of its target (q_next, dq_next; relabeled here),
        the forward advance of the periodicity [m] and the strike's impulse (None: no impact
        rows): ``periodic`` or ``continuity_q``, then ``impact`` and ``lift_velocity``, or
        ``periodic_dq`` or ``continuity_dq``.  The stage-wise NLP (:mod:`.stagewise`) writes the
        periodicity with these too."""
        f, n = self.robot.functions, self.robot.nq
        mir = self.robot.mirror
        out = {}
        if edge.relabel:  # physical post-edge state = R(next start) (R is an involution)
            q_phys, dq_phys = mir.q(q_next), mir.q(dq_next)
            out["periodic"] = q_end - q_phys - ca.vertcat(advance, ca.DM.zeros(n - 1))
        else:
            q_phys, dq_phys = q_next, dq_next
            out["continuity_q"] = q_end - q_phys
        if edge.strike:
            if impulse is not None:
                rows = stance_rows(self.cycle.physical_target(edge).stance).tolist()
                out["impact"] = self._impact_rows(q_end, dq_end, dq_phys, impulse, rows)
            if edge.lift:  # the lifting foot leaves the ground moving up
                vz = ca.mtimes(f["foot_jacobian"](q_end), dq_phys)[2::3]
                out["lift_velocity"] = ca.vertcat(*[vz[LEGS.index(leg)] for leg in edge.lift])
        else:
            out["periodic_dq" if edge.relabel else "continuity_dq"] = dq_end - dq_phys
        return out

    def _edges(self, b, mg):
        cycle = self.cycle
        for v, domain in enumerate(cycle.domains):
            edge = cycle.edge_from(domain.name)
            w = cycle.index(edge.target)
            pre = f"{cycle.name}/{domain.name}->{edge.target}"
            src, dst = self.vars[v], self.vars[w]
            lam_imp = None
            if edge.strike:
                target = cycle.physical_target(edge)
                rows = stance_rows(target.stance).tolist()
                imp0 = self._impulse_initial(v, target, self._seed)
                lam_imp = b.var(f"{pre}/impulse", (len(rows), 1), -np.inf, np.inf, imp0, scale=1.0)
            terms = self.edge_terms(edge, src["q"][:, -1], src["dq"][:, -1], dst["q"][:, 0], dst["dq"][:, 0],
                                    self.speed_var * sum(V["T"] for V in self.vars), lam_imp)
            first = "periodic" if edge.relabel else "continuity_q"
            b.con(f"{pre}/{first}", terms[first])
            if edge.strike:
                block = self._impact_block(v, w, f"{pre}/impact", rows, edge.relabel)
                if block is not None:
                    b.point_con(*block)
                else:
                    b.con(f"{pre}/impact", terms["impact"])
                if edge.lift:
                    b.con(f"{pre}/lift_velocity", terms["lift_velocity"], 0.0, np.inf)
            else:
                name = "periodic_dq" if edge.relabel else "continuity_dq"
                b.con(f"{pre}/{name}", terms[name])

    def structured(self, compile="never", say=None):
        """The :class:`StructuredDerivatives` (``jac_g``, ``hess_lag``) of this NLP."""
        points = {blk.name for blk in self.b.points}
        groups = {}  # the other rows, grouped by kind: differentiated group by group
        for expr, (name, start, _) in zip(self.b.g, self.b.gblocks):
            if name in points:
                continue
            exprs, rows = groups.setdefault(name.rsplit("/", 1)[-1], ([], []))
            exprs.append(expr)
            rows.append(start + np.arange(expr.shape[0]))
        rest = [(ca.vertcat(*e), np.concatenate(r)) for e, r in groups.values()]
        return StructuredDerivatives(self.x, self.f, rest, self.b.points, self.b.ng, compile, say)

    # ------------------------------------------------------------------ evaluation helpers
    def bounds(self):
        """(x0, lbx, ubx, lbg, ubg), scaled; the speed variable is fixed at :attr:`speed`."""
        b = self.b
        x0 = np.concatenate(b.x0) if self._x0 is None else self._x0.copy()
        lbx, ubx = np.concatenate(b.lbx), np.concatenate(b.ubx)
        i = b.index(self._speed_name)
        x0[i] = lbx[i] = ubx[i] = self.speed
        return x0, lbx, ubx, np.concatenate(b.lbg), np.concatenate(b.ubg)

    def unscale(self, x):
        return np.asarray(x).ravel() * np.concatenate(self.b.scale)

    def block_violations(self, g):
        """[(name, max violation, index of the worst row within the block)] sorted, worst first."""
        g = np.asarray(g).ravel()
        lbg, ubg = np.concatenate(self.b.lbg), np.concatenate(self.b.ubg)
        viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        out = []
        for name, a, z in self.b.gblocks:
            seg = viol[a:z]
            i = int(np.argmax(seg))
            out.append((name, float(seg[i]), i))
        return sorted(out, key=lambda r: -r[1])
