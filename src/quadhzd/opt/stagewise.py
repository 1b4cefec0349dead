"""The gait NLP of a :class:`~quadhzd.opt.problem.GaitProblem` ordered by stages, for an
OCP-structured interior-point solver (FATROP, :mod:`.fatrop`).

Such a solver factorizes the KKT system stage by stage (a Riccati recursion) instead of as one
sparse matrix.  It needs the NLP in the form

    z = (x_0, u_0, x_1, u_1, ..., x_N, u_N),
    g = (x_1 - F_0(x_0, u_0), c_0(x_0, u_0), x_2 - F_1(x_1, u_1), c_1(x_1, u_1), ..., c_N(x_N, u_N)),

every row of stage s reading the states x_s and controls u_s only (the gap-closing rows
x_{s+1} - F_s also x_{s+1}, with coefficient 1), and a Lagrangian Hessian that is block
diagonal by stage.

The layout here: one stage per collocation interval, and one *junction* stage at the end of
every domain.  Interval stage k of domain v has as states the joint values of the interval's
first point (q, dq, ddq of the free joints), the domain's shared unknowns (the Bezier
coefficients alpha_v and the duration T_v: the free-time trick of FATROP's demos, constants
carried as states) and a carry; its controls are the first point's torques and forces, every
interior point (Hermite-Simpson's midpoint) and the joint values of the interval's last point
(so that the transcription's defects are rows of one stage: collocation points among the
stage's controls), and in the domain's last interval also the last point's torques and forces.
The junction stage of domain v has as states the domain's last point, alpha_v, T_v and the
carry; its controls are the impulse of the strike and the next domain's first point and shared
unknowns (so that the impact and continuity rows are rows of one stage), or, in the last
domain, the target speed.  The gap-closing rows are copies (a state of stage s+1 equals the
same variable in stage s), except the *carry*: the full first state of the cycle (q, dq of
domain 0's first point, 2 nq values, defined in the first stage) and the elapsed time (the
sum of the durations so far), which the last stage needs for the periodicity.

Every row of the NLP is a row of this one, read with the copies of its variables in the stage
it is placed in: the point blocks (dynamics, clearance, apex, impact) are the same
:class:`~quadhzd.opt.structured.PointBlock` functions (so the same compiled libraries) with their
inputs moved; the other rows are the same expressions with their variables substituted; the
periodicity rows read the carry instead of domain 0's variables (the same values: see
:meth:`StagewiseNLP.lift`).  So the solutions of this NLP are those of the original one, and
:meth:`StagewiseNLP.original` maps one back; tests/test_stagewise.py checks row by row that
both NLPs agree at a lifted point.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import OptionsError
from .structured import PointBlock, StructuredDerivatives


@dataclass
class Stage:
    """One stage: its states and controls, each entry an original variable (its position in the
    GaitProblem's x, >= 0) or a carry (-1 - its index in :attr:`StagewiseNLP.carry`)."""

    name: str
    states: list
    controls: list
    domain: int  # the domain it belongs to
    junction: bool  # the last stage of its domain (its controls: the next domain's start)

    @property
    def entries(self):
        return self.states + self.controls


class StagewiseNLP:
    """The stage-wise form of a :class:`~quadhzd.opt.problem.GaitProblem` (built on
    construction): the stages, the decision vector ``z``, the rows ``g`` with their bounds and
    names, the cost ``f``, and the maps between this NLP and the original one."""

    def __init__(self, problem):
        self.problem = problem
        self._check_chain()
        self.carry = self._carry_names()
        self.stages = self._layout()
        self._place()
        self._rows()

    # ------------------------------------------------------------------ layout
    def _check_chain(self):
        cycle = self.problem.cycle
        n = len(cycle.domains)
        for v, domain in enumerate(cycle.domains):
            if cycle.index(cycle.edge_from(domain.name).target) != (v + 1) % n:
                raise OptionsError("solver", f"solver: the stage-wise NLP needs the domains of {cycle.name} "
                                   "in the order of their edges (each domain's edge into the next one, "
                                   "the last one's into the first)")

    def _var(self, name):
        """Positions in the original x of variable ``name`` ((rows, cols)), or None."""
        raw = self.problem.b.raw.get(name)
        return None if raw is None else raw[1]

    def _carry_names(self):
        nq = self.problem.robot.nq
        names = [f"q0[{i}]" for i in range(nq)] + [f"dq0[{i}]" for i in range(nq)]
        if self._var(f"{self.problem.cycle.name}/{self.problem.cycle.domains[0].name}/T") is not None:
            names.append("elapsed")
        return names

    def _layout(self):
        p, cycle = self.problem, self.problem.cycle
        carry = [-1 - i for i in range(len(self.carry))]
        last = len(cycle.domains) - 1
        stages = []

        def cols(name, k):
            pos = self._var(name)
            return [] if pos is None or pos.shape[0] == 0 else pos[:, k].tolist()

        def shared(pre):
            out = []
            for nm in (f"{pre}/alpha", f"{pre}/T"):
                pos = self._var(nm)
                if pos is not None:
                    out += pos.ravel(order="F").tolist()
            return out

        for v, domain in enumerate(cycle.domains):
            pre = f"{cycle.name}/{domain.name}"
            P, N = len(p.taus[v]), p.nodes[v]
            stride = (P - 1) // N
            if stride * N != P - 1:
                raise OptionsError("solver", f"solver: transcription {p.tr.name}: {P} points for {N} "
                                   "intervals are not the same number per interval")

            def mesh(k, pre=pre):
                return cols(f"{pre}/q", k) + cols(f"{pre}/dq", k) + cols(f"{pre}/ddq", k)

            def forces(k, pre=pre):
                return cols(f"{pre}/u", k) + cols(f"{pre}/lam", k)

            for k in range(N):
                a, z = stride * k, stride * (k + 1)
                states = mesh(a) + shared(pre) + ([] if v == 0 and k == 0 else carry)
                controls = forces(a)
                for i in range(a + 1, z):
                    controls += mesh(i) + forces(i)
                controls += mesh(z) + (forces(z) if k == N - 1 else [])
                stages.append(Stage(f"{domain.name}[{k}]", states, controls, v, False))
            edge = cycle.edge_from(domain.name)
            impulse = self._var(f"{cycle.name}/{domain.name}->{edge.target}/impulse")
            controls = [] if impulse is None else impulse.ravel(order="F").tolist()
            if v < last:
                nxt = f"{cycle.name}/{cycle.domains[v + 1].name}"
                controls += (cols(f"{nxt}/q", 0) + cols(f"{nxt}/dq", 0) + cols(f"{nxt}/ddq", 0)
                             + shared(nxt))
            else:
                controls += self._var(p._speed_name).ravel().tolist()
            stages.append(Stage(f"{domain.name}->{edge.target}", mesh(P - 1) + shared(pre) + carry, controls,
                                v, True))
        return stages

    def _place(self):
        """Positions in z of every entry, the stage of each, and the home copy of each original
        variable (its first copy: the one that carries its bounds)."""
        nx_orig = self.problem.x.shape[0]
        self.offsets, self.where = [], []  # per stage: start in z; {entry: position in z}
        self.home = np.full(nx_orig, -1, dtype=np.int64)
        self._mask = [0] * nx_orig  # per original variable: the stages holding a copy (bits)
        stage_of, source = [], []  # per position in z
        for s, st in enumerate(self.stages):
            self.offsets.append(len(source))
            where = {}
            for e in st.entries:
                if e in where:
                    raise AssertionError(f"stage {st.name}: variable {e} twice")
                where[e] = len(source)
                if e >= 0:
                    if self.home[e] < 0:
                        self.home[e] = len(source)
                    self._mask[e] |= 1 << s
                stage_of.append(s)
                source.append(e)
            self.where.append(where)
        missing = np.flatnonzero(self.home < 0)
        if missing.size:
            raise AssertionError(f"stage-wise layout: {missing.size} variables in no stage")
        self.nz = len(source)
        self.stage_of, self.source = np.asarray(stage_of), np.asarray(source)
        self.z = ca.MX.sym("z", self.nz)
        self.nx = [len(st.states) for st in self.stages]
        self.nu = [len(st.controls) for st in self.stages]
        self._locals = {}

    def _local(self, s):
        """The original x (scaled, MX) as seen from stage s: each variable of the stage its copy
        there, the others 0."""
        if s not in self._locals:
            where = self.where[s]
            rows = [e for e in where if e >= 0]
            sel = ca.DM(ca.Sparsity.triplet(self.problem.x.shape[0], self.nz, rows, [where[e] for e in rows]), 1.0)
            self._locals[s] = ca.mtimes(sel, self.z)
        return self._locals[s]

    def _fits(self, deps):
        """The stages whose entries hold every variable of ``deps`` (as bits)."""
        mask = (1 << len(self.stages)) - 1
        for d in deps:
            mask &= self._mask[int(d)]
        return mask

    def _stage_for(self, deps, load=None):
        """The stage to place a row reading the variables ``deps`` in, of those that hold them
        all: the first (an equality on a point's variables then reads them as controls, which
        the Riccati recursion eliminates there), or with ``load`` (rows per stage so far) the
        one with the fewest rows (inequalities that only read a domain's shared unknowns, such
        as its joint limits, spread over its stages)."""
        mask = self._fits(deps)
        if not mask:
            raise OptionsError("solver", "solver: a row of the gait NLP reads variables of more than one "
                               "stage (the stage-wise NLP needs each row within one interval)")
        fits = [s for s in range(len(self.stages)) if mask >> s & 1]
        return fits[0] if load is None else min(fits, key=lambda s: (load[s], s))

    @staticmethod
    def _deps(fun):
        """Per output row of the function x -> rows, the variables it reads."""
        sp = fun.sparsity_jac(0, 0)
        colind, row = sp.colind(), sp.row()
        deps = [[] for _ in range(sp.size1())]
        for j in range(sp.size2()):
            for r in row[colind[j]:colind[j + 1]]:
                deps[r].append(j)
        return deps

    # ------------------------------------------------------------------ rows
    def _rows(self):
        p = self.problem
        b, cycle = p.b, p.cycle
        _, _, _, lbg0, ubg0 = p.bounds()
        n_stages = len(self.stages)
        periodic = f"{cycle.name}/{cycle.domains[-1].name}->{cycle.domains[0].name}/"
        load = [0] * n_stages
        point_names = {blk.name for blk in b.points}
        own = [[] for _ in range(n_stages)]  # per stage: its original rows
        equality = lbg0 == ubg0
        # the point blocks, column by column
        blocks = []
        for blk in b.points:
            if blk.name.startswith(periodic):
                continue
            stages = []
            for k in range(blk.n_points):
                s = self._stage_for(blk.index[:, k], None if equality[blk.rows[:, k]].all() else load)
                load[s] += blk.rows.shape[0]
                own[s] += blk.rows[:, k].tolist()
                stages.append(s)
            blocks.append((blk, stages))
        # the other rows by the variables they read, those with fewer candidate stages first
        rest = []  # (name, original rows, expression, stage of each row)
        for expr, (name, start, stop) in zip(b.g, b.gblocks):
            if name in point_names or name.startswith(periodic):
                continue
            deps = self._deps(ca.Function("deps", [p.x], [expr]))
            stage = [0] * (stop - start)
            for r in sorted(range(stop - start), key=lambda r: bin(self._fits(deps[r])).count("1")):
                stage[r] = self._stage_for(deps[r], None if equality[start + r] else load)
                load[stage[r]] += 1
                own[stage[r]].append(start + r)
            rest.append((name, np.arange(start, stop), expr, np.asarray(stage)))
        edges = self._periodic_rows(periodic)
        for _, rows, _ in edges:
            own[-1] += rows.tolist()
        # positions: per stage the gap rows into the next stage, then its own rows in the
        # order of the original NLP
        block_name = np.empty(lbg0.size, dtype=object)
        for name, a, z in b.gblocks:
            block_name[a:z] = name
        self.orig_row, self.names, gap_rows = [], [], []
        for s in range(n_stages):
            if s + 1 < n_stages:
                gap_rows += range(len(self.orig_row), len(self.orig_row) + self.nx[s + 1])
                self.orig_row += [-1] * self.nx[s + 1]
                self.names += [f"{cycle.name}/stage {self.stages[s + 1].name}/gap"] * self.nx[s + 1]
            self.orig_row += sorted(own[s])
            self.names += [block_name[r] for r in sorted(own[s])]
        self.ng_stage = [len(o) for o in own]
        self.orig_row = np.asarray(self.orig_row)
        self.ng = self.orig_row.size
        orig = self.orig_row >= 0
        self.new_row = np.full(lbg0.size, -1, dtype=np.int64)
        self.new_row[self.orig_row[orig]] = np.flatnonzero(orig)
        if (self.new_row < 0).any():
            raise AssertionError("stage-wise NLP: rows of the original NLP missing")
        new_of = self.new_row
        # the expressions: point blocks with their inputs moved, the other rows substituted
        pieces = []  # (MX column, positions)
        self.blocks = []
        for blk, stages in blocks:
            index, rows = np.empty_like(blk.index), np.empty_like(blk.rows)
            for k, s in enumerate(stages):
                index[:, k] = [self.where[s][int(e)] for e in blk.index[:, k]]
                rows[:, k] = new_of[blk.rows[:, k]]
            nb = PointBlock(blk.name, blk.fun, index, blk.consts, rows, blk.parts)
            self.blocks.append(nb)
            W = ca.reshape(self.z[index.ravel(order="F").tolist()], index.shape[0], nb.n_points)
            pieces.append((ca.vec(blk.fun.map(nb.n_points)(W, ca.DM(blk.consts))), rows.T.ravel()))
        self.rest = []  # (name, expression, positions): the rows that are not point blocks
        for name, rows, expr, stage in rest:
            exprs, pos = [], []
            for s in sorted(set(stage.tolist())):
                sel = np.flatnonzero(stage == s)
                exprs.append(ca.Function("rows", [p.x], [expr[sel.tolist()]])(self._local(s)))
                pos.append(new_of[rows[sel]])
            self.rest.append((name, ca.vertcat(*exprs), np.concatenate(pos)))
        for name, rows, expr in edges:
            self.rest.append((name, expr, new_of[rows]))
        gap = ca.vertcat(*[self._gap(s) for s in range(n_stages - 1)])
        self.rest.append((f"{cycle.name}/gap", gap, np.asarray(gap_rows, dtype=np.int64)))
        pieces += [(e, r) for _, e, r in self.rest]
        where = np.concatenate([r for _, r in pieces])
        if sorted(where.tolist()) != list(range(self.ng)):
            raise AssertionError("stage-wise NLP: rows missing or placed twice")
        inverse = np.empty(self.ng, dtype=np.int64)
        inverse[where] = np.arange(self.ng)
        self.g = ca.vertcat(*[e for e, _ in pieces])[inverse.tolist()]
        self.f = self._cost()

    def _gap(self, s):
        """x_{s+1} - F_s(x_s, u_s): copies, and the carry's definition (from the first stage:
        the cycle's first state and T_0) and its update (a junction adds the next duration)."""
        p = self.problem
        here, nxt, nq = self.where[s], self.stages[s + 1], p.robot.nq
        if s == 0:
            V = p.vars[0]
            first = ca.Function("first", [p.x], [V["q"][:, 0], V["dq"][:, 0], V["T"]])(self._local(0))
            defs = ca.vertcat(first[0], first[1], first[2] if len(self.carry) > 2 * nq else ca.DM(0, 1))
        elif self.stages[s].junction and len(self.carry) > 2 * nq:
            T = ca.Function("T", [p.x], [p.vars[nxt.domain]["T"]])(self._local(s))
        rows = []
        for i, e in enumerate(nxt.states):
            target = self.z[self.offsets[s + 1] + i]
            c = -1 - e
            if e >= 0:
                value = self.z[here[e]]
            elif s == 0:
                value = defs[c]
            elif self.stages[s].junction and self.carry[c] == "elapsed":
                value = self.z[here[e]] + T
            else:
                value = self.z[here[e]]
            rows.append(target - value)
        return ca.vertcat(*rows)

    def _periodic_rows(self, prefix):
        """The rows of the edge from the last domain into the first (the periodicity: the
        relabeled first state, and the advance of the speed times the elapsed time), read with
        the carry: [(block name, original rows, expression)], in the order of the original."""
        p = self.problem
        b, cycle, nq = p.b, p.cycle, p.robot.nq
        s = len(self.stages) - 1
        where = self.where[s]
        V = p.vars[-1]
        q_end, dq_end, speed = ca.Function("ends", [p.x], [V["q"][:, -1], V["dq"][:, -1], p.speed_var])(
            self._local(s))
        carry = ca.vertcat(*[self.z[where[-1 - c]] for c in range(len(self.carry))])
        elapsed = carry[2 * nq] if len(self.carry) > 2 * nq else p.t_half
        impulse = self._var(f"{prefix}impulse")
        lam = None if impulse is None else ca.vertcat(*[self.z[where[int(i)]] for i in impulse.ravel(order="F")])
        terms = p.edge_terms(cycle.edge_from(cycle.domains[-1].name), q_end, dq_end, carry[:nq],
                             carry[nq:2 * nq], speed * elapsed, lam)
        return [(name, np.arange(a, z), terms[name[len(prefix):]])
                for name, a, z in b.gblocks if name.startswith(prefix)]

    def _cost(self):
        """The cost, point by point (the transcription's quadrature of |u|^2 and the velocity
        regularization), each point's term in a stage that holds it."""
        p = self.problem
        total = 0
        for v, V in enumerate(p.vars):
            for k, w in enumerate(p.weights[v]):
                term = w * V["T"] * ca.sumsqr(V["u"][:, k])
                if p.options.velocity_weight:
                    term = term + p.options.velocity_weight * w * V["T"] * ca.sumsqr(V["dq"][6:, k])
                fun = ca.Function("term", [p.x], [term])
                total = total + fun(self._local(self._stage_for(self._deps(fun)[0])))
        return total / ((p.robot.mass * 9.81) ** 2 * 1e-2)

    # ------------------------------------------------------------------ maps
    def lift(self, x_scaled):
        """The point of this NLP that is the original NLP's ``x_scaled``: every copy its value,
        the carry the first state and the elapsed times."""
        p = self.problem
        x = np.asarray(x_scaled, float).ravel()
        z = np.zeros(self.nz)
        copies = self.source >= 0
        z[copies] = x[self.source[copies]]
        V = p.vars
        values = ca.Function("carry", [p.x], [V[0]["q"][:, 0], V[0]["dq"][:, 0]]
                             + [V[v]["T"] for v in range(len(V))])(x)
        q0, dq0 = np.array(values[0]).ravel(), np.array(values[1]).ravel()
        T = [float(t) for t in values[2:]]
        for j in np.flatnonzero(~copies):
            c = -1 - int(self.source[j])
            nq = p.robot.nq
            if c < nq:
                z[j] = q0[c]
            elif c < 2 * nq:
                z[j] = dq0[c - nq]
            else:  # elapsed: the durations of the domains up to this stage's
                z[j] = sum(T[:self.stages[int(self.stage_of[j])].domain + 1])
        return z

    def original(self, z):
        """The original NLP's (scaled) x of a point of this NLP: each variable's home copy."""
        return np.asarray(z, float).ravel()[self.home]

    def bounds(self, problem=None):
        """(z0, lbz, ubz, lbg, ubg) of ``problem`` (default: the one this NLP was built from; a
        :meth:`~quadhzd.opt.problem.GaitProblem.retarget` of it has the same layout): the
        bounds of each variable on its home copy, the other copies and the carry free."""
        x0, lbx, ubx, lbg0, ubg0 = (problem or self.problem).bounds()
        z0 = self.lift(x0)
        lbz, ubz = np.full(self.nz, -np.inf), np.full(self.nz, np.inf)
        lbz[self.home], ubz[self.home] = lbx, ubx
        orig = self.orig_row >= 0
        lbg, ubg = np.zeros(self.ng), np.zeros(self.ng)
        lbg[orig], ubg[orig] = lbg0[self.orig_row[orig]], ubg0[self.orig_row[orig]]
        return z0, lbz, ubz, lbg, ubg

    def original_g(self, g):
        """The original NLP's g from this one's (each original row's image)."""
        return np.asarray(g, float).ravel()[self.new_row]

    def structured(self, compile="never", say=None):
        """The :class:`StructuredDerivatives` of this NLP (the same point functions as the
        original's, so the same compiled libraries)."""
        groups = {}
        for name, expr, rows in self.rest:
            exprs, rs = groups.setdefault(name.rsplit("/", 1)[-1], ([], []))
            exprs.append(expr)
            rs.append(rows)
        rest = [(ca.vertcat(*e), np.concatenate(r)) for e, r in groups.values()]
        return StructuredDerivatives(self.z, self.f, rest, self.blocks, self.ng, compile, say)

    def check_structure(self, jac_sparsity, hess_sparsity):
        """Raise unless the Jacobian has the stage structure (rows of a stage read its states
        and controls only; gap rows also the next states, with coefficient 1) and the Hessian is
        block diagonal by stage (FATROP drops entries outside the blocks without a word)."""
        r, c = (np.asarray(a) for a in hess_sparsity.get_triplet())
        bad = self.stage_of[r] != self.stage_of[c]
        if bad.any():
            raise AssertionError(f"stage-wise NLP: {int(bad.sum())} Hessian entries couple two stages")
        r, c = (np.asarray(a) for a in jac_sparsity.get_triplet())
        row_stage = np.empty(self.ng, dtype=np.int64)
        pos = 0
        for s in range(len(self.stages)):
            n = (self.nx[s + 1] if s + 1 < len(self.stages) else 0) + self.ng_stage[s]
            row_stage[pos:pos + n] = s
            pos += n
        gap = self.orig_row < 0
        cs, rs = self.stage_of[c], row_stage[r]
        ok = (cs == rs) | (gap[r] & (cs == rs + 1))
        if not ok.all():
            raise AssertionError(f"stage-wise NLP: {int((~ok).sum())} Jacobian entries outside their stage")
