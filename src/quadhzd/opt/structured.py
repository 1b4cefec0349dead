"""Derivatives of the gait NLP assembled from per-point blocks.

Most of the NLP is one small function applied at every collocation point (the dynamics row:
about 2,700 instructions, 100 inputs).  CasADi's automatic route expands the whole NLP into one
SX graph and differentiates it as a whole: on the Vision 60 trot that generates a 9.7 million
instruction Hessian and takes about 25 s, two thirds of the solve.  Here each such block is
differentiated once, per domain, as a function of the decision variables it reads (its
Jacobian and the Hessian of mu' F), and the per-point results are scattered into the NLP's
sparse Jacobian and Lagrangian Hessian by constant sparse matrices (shared variables such as
the Bezier coefficients and the duration receive sums).  The swing clearance, apex and impact
rows are point blocks too (with one point or a few); the rest of the NLP (cost, defects,
guards, periodicity, ...) is small and goes CasADi's automatic route.

The per-point Jacobian and Hessian functions are the hot spots of every iteration, and they are
small and fixed per (robot, domain, options): :mod:`quadhzd.opt.compiled` compiles them to C
where a compiler is present and caches the libraries, falling back to CasADi's virtual machine.

``check_derivatives`` compares the assembly with CasADi's automatic derivatives of the same NLP:
the independent check of this module (see tests/test_structured.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import compiled


@dataclass
class PointBlock:
    """Constraint rows g[rows[:, k]] = fun(x[index[:, k]], consts[:, k]) for every point k.

    ``fun`` is an SX :class:`casadi.Function` (w, c) -> r with w the decision variables the
    block reads (as stored in x, i.e. scaled) and c constants (Bezier basis values, ...).
    """

    name: str
    fun: ca.Function
    index: np.ndarray  # (nw, P) positions in x
    consts: np.ndarray  # (nc, P)
    rows: np.ndarray | None = None  # (nr, P) positions in g, set when the block is placed
    # optional (lift, inner) with fun(w, c) = inner(lift(w, c)): the Hessian is then taken in
    # the inner function's space and mapped back by the chain rule (see block_derivative_functions)
    parts: tuple | None = None

    @property
    def n_points(self):
        return self.index.shape[1]


def block_derivative_functions(fun, parts=None):
    """(jacobian, hessian) SX functions of a point function (w, c) -> r, named after it.

    jacobian: (w, c) -> dr/dw (sparse); hessian: (w, c, mu) -> triu(d2 (mu' r) / dw2).

    ``parts`` = (lift, inner) with r = inner(lift(w, c)), lift: (w, c) -> z and inner: z -> r,
    takes the Hessian in z and maps it back by the chain rule,
    d2/dw2 = A' H_z A + sum_i (dL/dz_i) d2 z_i/dw2 with A = dz/dw.  For the gait's dynamics
    rows z = (q, dq, ddq, u, lam) and the lift puts the Bezier outputs into the actuated joints:
    differentiating the whole composition twice lets the Bezier coefficients into every
    intermediate of the dynamics; the chain rule keeps them out (the same values to 1e-14),
    with about half the code and half the time per point.
    """
    name = fun.name()
    w = ca.SX.sym("w", fun.size1_in(0))
    c = ca.SX.sym("c", fun.size1_in(1))
    r = fun(w, c)
    mu = ca.SX.sym("mu", r.shape[0])
    jac = ca.Function(f"{name}_jac", [w, c], [ca.jacobian(r, w)], ["w", "c"], ["jac"])
    if parts is None:
        hw = ca.hessian(ca.dot(mu, r), w)[0]
    else:
        lift, inner = parts
        z = lift(w, c)
        z_sym = ca.SX.sym("z", z.shape[0])
        hz, gz = ca.hessian(ca.dot(mu, inner(z_sym)), z_sym)  # and the gradient dL/dz
        hz, gz = ca.Function("inner_hess", [z_sym, mu], [hz, gz])(z, mu)
        g_sym = ca.SX.sym("g", z.shape[0])
        curvature = ca.Function("lift_curvature", [w, c, g_sym], [ca.hessian(ca.dot(g_sym, z), w)[0]])
        a = ca.jacobian(z, w)
        hw = ca.mtimes(a.T, ca.mtimes(hz, a)) + curvature(w, c, gz)
    hess = ca.Function(f"{name}_hess", [w, c, mu], [ca.triu(hw)], ["w", "c", "mu"], ["hess"])
    return jac, hess


def _scatter(n_rows, n_cols, rows, cols, sum_duplicates):
    """Sparsity of the assembled matrix and the constant (nnz x len(rows)) scatter matrix."""
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    key = cols * n_rows + rows
    uniq, inverse = np.unique(key, return_inverse=True)  # sorted by column, then row: CCS order
    if not sum_duplicates and len(uniq) != len(key):
        raise RuntimeError("structured derivatives: two blocks write the same Jacobian entry")
    ucols, urows = np.divmod(uniq, n_rows)
    colind = np.searchsorted(ucols, np.arange(n_cols + 1)).tolist()
    sp = ca.Sparsity(n_rows, n_cols, colind, urows.tolist())
    # one 1 per column j, in row inverse[j]: the column pointers are 0, 1, ..., len(key)
    pattern = ca.Sparsity(len(uniq), len(key), list(range(len(key) + 1)), inverse.ravel().tolist())
    return sp, ca.DM(pattern, 1.0)


class StructuredDerivatives:
    """The ``jac_g`` and ``hess_lag`` functions of an NLP with point blocks, for ``nlpsol``.

    x: the NLP's MX decision vector; f: the cost; rest: [(expression, positions in g)] of the
    rows that are not point blocks; blocks: the placed point blocks; ng: the number of rows.
    ``compile``: "auto" compiles the per-point derivative functions to C where a compiler is
    present (:mod:`quadhzd.opt.compiled`) and waits for it, "background" uses the libraries
    already cached and compiles the others in the background for later solves (this one runs
    them on the virtual machine), "never" keeps CasADi's virtual machine.
    """

    def __init__(self, x, f, rest, blocks, ng, compile="never", say=None):
        nx = x.shape[0]
        self.nx, self.ng = nx, ng
        self.functions = {}  # point function name -> (jacobian, hessian)
        self.compiled = []
        names = list(dict.fromkeys(blk.fun.name() for blk in blocks))  # equal blocks share functions
        block_of = {blk.fun.name(): blk for blk in blocks}
        # a function evaluated at one point per iteration is compiled for compile time
        most = {name: max(blk.n_points for blk in blocks if blk.fun.name() == name) for name in names}
        self.quick = {f"{name}_{kind}" for name in names if most[name] == 1 for kind in ("jac", "hess")}
        build = []
        for name in names:
            pair = None
            if compile != "never":
                pair = tuple(compiled.load(f"{name}_{kind}", compile, f"{name}_{kind}" in self.quick)
                             for kind in ("jac", "hess"))
                pair = pair if None not in pair else None
            if pair is None:
                pair = block_derivative_functions(block_of[name].fun, block_of[name].parts)
                build += list(pair)
            else:
                self.compiled += [f"{name}_jac", f"{name}_hess"]
            self.functions[name] = pair
        self.background = []  # names compiled in the background for later solves
        if build and compile == "background":
            self.background = compiled.compile_in_background(build, compile, say, self.quick)
        elif build and compile != "never":
            done = compiled.compile_functions(build, compile, say, self.quick)
            self.functions = {k: tuple(done.get(fn.name(), fn) for fn in pair) for k, pair in self.functions.items()}
            self.compiled += sorted(done)
        # the other rows, group by group (one Hessian of the whole rest costs more than the
        # sum of the groups': a larger coloring problem), and the cost on its own
        xs = ca.SX.sym("x", nx)
        lam_f = ca.SX.sym("lam_f")
        self.cost = ca.Function("nlp_f", [x], [f]).expand()
        fs = self.cost(xs)
        self._grad_f = ca.Function("nlp_grad_f", [xs, ca.SX.sym("p", 0)], [fs, ca.gradient(fs, xs)],
                                   ["x", "p"], ["f", "grad_f_x"])
        self._rest = []  # (jacobian nz function or None, hessian nz function or None, rows)
        j_rows, j_cols, h_rows, h_cols = [], [], [], []
        hf = ca.triu(ca.hessian(lam_f * fs, xs)[0])
        self._cost_hess = ca.Function("cost_hess", [xs, lam_f], [ca.vec(hf.nz[:])])
        r, c = hf.sparsity().get_triplet()
        h_rows.append(np.asarray(r, np.int64))
        h_cols.append(np.asarray(c, np.int64))
        for i, (expr, rows) in enumerate(rest):
            gs = ca.Function(f"rest{i}", [x], [expr]).expand()(xs)
            lam = ca.SX.sym("lam", gs.shape[0])
            jr = ca.jacobian(gs, xs)
            hr = ca.triu(ca.hessian(ca.dot(lam, gs), xs)[0])
            rows = np.asarray(rows, np.int64)
            jfun = ca.Function(f"rest{i}_jac", [xs], [ca.vec(jr.nz[:])]) if jr.nnz() else None
            hfun = ca.Function(f"rest{i}_hess", [xs, lam], [ca.vec(hr.nz[:])]) if hr.nnz() else None
            self._rest.append((jfun, hfun, rows))
            r, c = jr.sparsity().get_triplet()
            j_rows.append(rows[np.asarray(r, np.int64)])
            j_cols.append(np.asarray(c, np.int64))
            r, c = hr.sparsity().get_triplet()
            h_rows.append(np.asarray(r, np.int64))
            h_cols.append(np.asarray(c, np.int64))
        for blk in blocks:
            jac, hess = self.functions[blk.fun.name()]
            P = blk.n_points
            jb_r, jb_c = (np.asarray(a, np.int64) for a in jac.sparsity_out(0).get_triplet())
            j_rows.append(blk.rows[jb_r].T.ravel())  # point-major, as the mapped output's nonzeros
            j_cols.append(blk.index[jb_c].T.ravel())
            hb_r, hb_c = (np.asarray(a, np.int64) for a in hess.sparsity_out(0).get_triplet())
            gi, gj = blk.index[hb_r], blk.index[hb_c]
            h_rows.append(np.minimum(gi, gj).T.ravel())  # the global upper triangle
            h_cols.append(np.maximum(gi, gj).T.ravel())
            assert gi.shape == (len(hb_r), P)
        self.jac_sparsity, self._jac_scatter = _scatter(ng, nx, np.concatenate(j_rows), np.concatenate(j_cols), False)
        self.hess_sparsity, self._hess_scatter = _scatter(nx, nx, np.concatenate(h_rows), np.concatenate(h_cols), True)
        self.blocks = blocks

    def _pieces(self, x, lam=None):
        parts = []
        for blk in self.blocks:
            jac, hess = self.functions[blk.fun.name()]
            P = blk.n_points
            W = ca.reshape(x[blk.index.ravel(order="F").tolist()], blk.index.shape[0], P)
            C = ca.DM(blk.consts)
            if lam is None:
                parts.append(ca.vec(jac.map(P)(W, C).nz[:]))
            else:
                M = ca.reshape(lam[blk.rows.ravel(order="F").tolist()], blk.rows.shape[0], P)
                parts.append(ca.vec(hess.map(P)(W, C, M).nz[:]))
        return parts

    def grad_f(self):
        """nlpsol's ``grad_f`` option: (x, p) -> (f, grad_f_x), from the expanded cost."""
        return self._grad_f

    def jac_g(self, g_fun):
        """nlpsol's ``jac_g`` option: (x, p) -> (g, jac_g_x); ``g_fun``: x -> g."""
        x, p = ca.MX.sym("x", self.nx), ca.MX.sym("p", 0)
        nz = ca.vertcat(*[jf(x) for jf, _, _ in self._rest if jf is not None], *self._pieces(x))
        J = ca.MX(self.jac_sparsity, ca.mtimes(self._jac_scatter, nz))
        return ca.Function("nlp_jac_g", [x, p], [g_fun(x), J], ["x", "p"], ["g", "jac_g_x"])

    def hess_lag(self):
        """nlpsol's ``hess_lag`` option: (x, p, lam_f, lam_g) -> triu of the Lagrangian Hessian."""
        x, p = ca.MX.sym("x", self.nx), ca.MX.sym("p", 0)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.ng)
        rest = [hf(x, lam_g[rows.tolist()]) for _, hf, rows in self._rest if hf is not None]
        nz = ca.vertcat(self._cost_hess(x, lam_f), *rest, *self._pieces(x, lam_g))
        H = ca.MX(self.hess_sparsity, ca.mtimes(self._hess_scatter, nz))
        return ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [H],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


def check_derivatives(problem, x=None, lam_g=None, lam_f=1.0, seed=0):
    """Max abs difference of the assembled Jacobian and Hessian from CasADi's automatic ones.

    Evaluated at x (default: the seed, perturbed) and random multipliers.  Returns
    (jacobian error, hessian error, jacobian scale, hessian scale).
    """
    rng = np.random.default_rng(seed)
    x0, *_ = problem.bounds()
    x = x0 + 1e-2 * rng.standard_normal(x0.shape) if x is None else np.asarray(x, float)
    lam_g = rng.standard_normal(problem.g.shape[0]) if lam_g is None else lam_g
    sd = problem.structured()
    g_fun = ca.Function("g", [problem.x], [problem.g])
    J_s = sd.jac_g(g_fun)(x, [])[1]
    H_s = sd.hess_lag()(x, [], lam_f, lam_g)
    nlp = ca.Function("nlp", [problem.x], [problem.f, problem.g]).expand()
    xs = ca.SX.sym("x", problem.x.shape[0])
    fs, gs = nlp(xs)
    lf, lg = ca.SX.sym("lf"), ca.SX.sym("lg", gs.shape[0])
    J_a = ca.Function("ja", [xs], [ca.jacobian(gs, xs)])(x)
    H_a = ca.Function("ha", [xs, lf, lg], [ca.triu(ca.hessian(lf * fs + ca.dot(lg, gs), xs)[0])])(x, lam_f, lam_g)
    dj = np.abs(np.array(ca.densify(J_s - J_a))).max()
    dh = np.abs(np.array(ca.densify(H_s - H_a))).max()
    return dj, dh, np.abs(np.array(ca.densify(J_a))).max(), np.abs(np.array(ca.densify(H_a))).max()
