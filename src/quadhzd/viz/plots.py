"""Publication figures of a :class:`~quadhzd.io.gaitfile.Gait` (matplotlib, object-oriented API).

Every function returns :class:`matplotlib.figure.Figure` objects built only from the gait's
arrays (no pyplot state, works headless).  By default the figures show the *full* cycle: the
designed half cycle followed by its left/right mirror (``n_half=2``); mirrored domains are
marked with a prime (D1').

- :func:`phase_portraits` -- one q vs q-dot figure per actuated joint (domain switches and
  impacts marked), as in the paper's Fig. 6;
- :func:`compare_phase_portraits` -- designed orbit (red) against simulated runs (cyan), a
  legs x joint-groups grid, as in the paper's Figs. 7 and 8;
- :func:`joint_trajectories`, :func:`torques` (with the +-effort limit),
  :func:`contact_forces` (normal forces and friction-cone usage), :func:`footfall_diagram`,
  :func:`body_states` (height, roll, pitch, forward speed);
- :func:`convergence` (the section error of closed-loop runs) and :func:`spectrum` (eigenvalues
  of a Poincare map against the unit circle);
- :func:`save_all` writes them all with predictable names, atomically.

Legs keep one colour everywhere (left legs warm, right legs cool, as in the paper's Fig. 4;
rear legs dashed): see :data:`LEG_COLORS` and :data:`LEG_STYLES`.
"""

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ..errors import QuadhzdError
from ..io.files import atomic_write

LEG_COLORS = {"FL": "#ff7f0e", "RL": "#8c564b", "FR": "#1f77b4", "RR": "#17becf"}
LEG_STYLES = {"FL": "-", "FR": "-", "RL": "--", "RR": "--"}  # rear legs dashed: trots overlap
DESIGNED_COLOR = "#d62728"  # paper: designed orbit in red
SIMULATED_COLOR = "#17becf"  # paper: experiment / simulation in cyan
GROUP_LABELS = {"hip_roll": "hip roll", "hip_pitch": "hip pitch", "knee": "knee"}
GROUP_SHORT = {"hip_roll": "HR", "hip_pitch": "HP", "knee": "K"}
DEFAULT_EFFORT_LIMIT = 50.0  # N m, the paper's bound ||u||_inf <= 50
FORMATS = ("png", "pdf")
_FALLBACK = ["#2ca02c", "#9467bd", "#e377c2", "#7f7f7f", "#bcbd22", "#d62728"]
_DOMAIN_COLORS = ["#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d"]


# ---------------------------------------------------------------------- naming and data
def leg_color(foot, feet=None):
    if foot in LEG_COLORS:
        return LEG_COLORS[foot]
    i = list(feet).index(foot) if feet and foot in feet else 0
    return _FALLBACK[i % len(_FALLBACK)]


def leg_style(foot):
    return LEG_STYLES.get(foot, "-")


def joint_info(gait):
    """Per actuated joint: dict(index, foot, group, label, stem, q_col).

    The foot comes from the layout's ``joint_feet``, else from the joint's name (a token equal to
    a foot name), else from the ``joint_groups`` convention (entry i belongs to ``feet[i]``).
    """
    lay = gait.layout
    feet = list(lay.feet)
    names = list(lay.actuated)
    group_of, foot_of = {}, {}
    for g, idx in lay.joint_groups.items():
        for i, j in enumerate(idx):
            group_of.setdefault(j, g)
            if len(idx) == len(feet):
                foot_of.setdefault(j, feet[i])
    explicit = lay.joint_feet
    cols = gait.actuated_q_columns()
    out, seen = [], set()
    for j, name in enumerate(names):
        tokens = name.replace("-", "_").replace(".", "_").split("_")
        foot = (explicit[j] if explicit else next((f for f in feet if f in tokens), None)
                or foot_of.get(j))
        group = group_of.get(j)
        label = " ".join(x for x in (foot, GROUP_LABELS.get(group, group)) if x) or name
        stem = "_".join(x for x in (foot, group) if x) or f"joint{j}"
        stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in stem)
        if stem in seen:
            stem = f"{stem}_{j}"
        seen.add(stem)
        out.append({"index": j, "foot": foot, "group": group, "label": label, "stem": stem,
                    "name": name, "q_col": cols[j]})
    return out


def _group_rows(gait):
    """[(group key, [actuated indices])] covering every actuated joint once."""
    rows, used = [], set()
    groups = gait.layout.joint_groups
    order = [g for g in GROUP_LABELS if g in groups] + [g for g in groups if g not in GROUP_LABELS]
    for g, idx in ((g, groups[g]) for g in order):
        idx = [j for j in idx if j not in used]
        if idx:
            rows.append((g, idx))
            used.update(idx)
    rest = [j for j in range(gait.layout.nu) if j not in used]
    if rest:
        rows.append(("other", rest))
    return rows


def _cycle(gait, n_half):
    t, q, dq, u, lam, dom = gait.full_cycle(n_half)
    k = gait.t.size
    half = np.repeat(np.arange(n_half), k)
    stance = gait.full_cycle_stance(n_half)
    # blocks: contiguous rows of one (half, domain)
    key = half * 1000 + dom
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], key.size]
    blocks = [(int(s), int(e), int(dom[s]), int(half[s])) for s, e in zip(starts, ends)]
    return {"t": t, "q": q, "dq": dq, "u": u, "lam": lam, "domain": dom, "half": half,
            "stance": stance, "blocks": blocks}


def _domain_name(gait, v, h):
    return gait.cycle.domains[v].name + ("\u2032" if h % 2 else "")


def _edge_kind(gait, v_from, v_to, relabel):
    """"impact" (a foot strikes) or "liftoff" of the edge from domain ``v_from`` to ``v_to``."""
    cyc = gait.cycle
    edges = [e for e in cyc.edges if cyc.index(e.source) == v_from and cyc.index(e.target) == v_to]
    kinds = [("impact" if e.strike else "liftoff", bool(e.relabel)) for e in edges]
    for kind, rel in kinds:
        if rel == relabel:
            return kind
    return kinds[0][0] if kinds else None


def _switches(gait, cyc):
    """[(row_pre, row_post, kind)] at each block boundary of the cycle."""
    out = []
    blocks = cyc["blocks"]
    for (_s0, e0, v0, h0), (s1, _, v1, h1) in zip(blocks[:-1], blocks[1:]):
        out.append((e0 - 1, s1, _edge_kind(gait, v0, v1, h1 != h0)))
    return out


def _mark_domains(ax, gait, cyc, label_top=True):
    """Shade alternate domains, draw switch lines, name domains along the top."""
    t = cyc["t"]
    for i, (s, e, v, h) in enumerate(cyc["blocks"]):
        if i % 2:
            ax.axvspan(t[s], t[e - 1], color="0.92", zorder=0, lw=0)
        if label_top:
            ax.text(0.5 * (t[s] + t[e - 1]), 1.01, _domain_name(gait, v, h),
                    transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7,
                    color="0.3")
    for _pre, post, kind in _switches(gait, cyc):
        ax.axvline(t[post], color="0.5", lw=0.6, ls="--" if kind == "impact" else ":",
                   zorder=0.5)
    ax.set_xlim(t[0], t[-1])


def _switch_legend_handles():
    return [Line2D([], [], color="0.5", lw=0.6, ls="--", label="impact"),
            Line2D([], [], color="0.5", lw=0.6, ls=":", label="lift-off")]


def _title(gait, what):
    return f"{gait.robot} {gait.gait}: {what}"


def _new_figure(rows, cols=1, width=7.0, height_per_row=2.0, sharex=True):
    fig = Figure(figsize=(width, max(2.8, height_per_row * rows + 0.8)), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, axes


def _min_span(ax, values, span):
    """Show at least ``span`` of y range around ``values`` (no 1e-13 axes for flat data)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size:
        lo, hi = float(values.min()), float(values.max())
        if hi - lo < span:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)


# ---------------------------------------------------------------------- figures
def phase_portraits(gait, n_half=2):
    """{"phase_<foot>_<group>": Figure}: q vs q-dot of each actuated joint over the cycle.

    Each domain is one colour (its mirror dashed, named with a prime); circles mark domain
    switches and a black segment joins the pre- and post-impact states at each impact.
    """
    cyc = _cycle(gait, n_half)
    q, dq = cyc["q"], cyc["dq"]
    figs = {}
    for info in joint_info(gait):
        c = info["q_col"]
        fig = Figure(figsize=(5.4, 3.6), layout="constrained")
        ax = fig.add_subplot()
        for s, e, v, h in cyc["blocks"]:
            ax.plot(q[s:e, c], dq[s:e, c], color=_DOMAIN_COLORS[v % len(_DOMAIN_COLORS)],
                    ls="--" if h % 2 else "-", lw=1.4, label=_domain_name(gait, v, h))
        sw = _switches(gait, cyc)
        if sw:
            pre = [p for p, _, _ in sw]
            ax.plot(q[pre, c], dq[pre, c], "o", mfc="none", mec="k", ms=5, ls="none",
                    label="domain switch")
            first = True
            for p, post, kind in sw:
                if kind == "impact":
                    ax.plot(q[[p, post], c], dq[[p, post], c], color="k", lw=1.0,
                            marker="x", ms=5, label="impact (pre\u2192post)" if first else None)
                    first = False
        ax.plot(q[0, c], dq[0, c], marker=">", color="k", ls="none", ms=6, label="start")
        ax.set_xlabel(f"{info['label']} angle $q$ [rad]")
        ax.set_ylabel(f"{info['label']} rate $\\dot q$ [rad/s]")
        ax.set_title(f"{gait.gait}: {info['label']}", fontsize=10)
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.xaxis.set_major_locator(MaxNLocator(6))
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False,
                  borderaxespad=0.0)
        figs[f"phase_{info['stem']}"] = fig
    return figs


def compare_phase_portraits(gait, runs, n_half=2, run_label="simulated"):
    """Designed orbit (red) vs simulated runs (cyan): a legs x joint-groups grid of phase
    portraits.  ``runs`` is a list of ``(q, dq)`` arrays of shape (K_i, 18)."""
    checked = []
    for i, run in enumerate(runs):
        try:
            rq, rdq = (np.asarray(a, dtype=float) for a in run)
        except (TypeError, ValueError):
            raise QuadhzdError(f"runs[{i}]: expected a (q, dq) pair of arrays") from None
        nq = gait.q.shape[1]
        if rq.ndim != 2 or rq.shape[1] != nq or rdq.shape != rq.shape:
            raise QuadhzdError(f"runs[{i}]: q {rq.shape} and dq {rdq.shape} must both be "
                               f"(K, {nq})")
        checked.append((rq, rdq))
    cyc = _cycle(gait, n_half)
    infos = joint_info(gait)
    groups = [g for g, _ in _group_rows(gait)]
    feet = [f for f in gait.feet if any(i["foot"] == f for i in infos)] or [None]
    fig = Figure(figsize=(2.6 * len(groups), 2.3 * len(feet) + 0.6), layout="constrained")
    axes = fig.subplots(len(feet), len(groups), squeeze=False)
    for r, foot in enumerate(feet):
        for cidx, g in enumerate(groups):
            ax = axes[r, cidx]
            match = [i for i in infos if i["foot"] == foot and (i["group"] or "other") == g]
            if not match:
                ax.set_visible(False)
                continue
            info = match[0]
            c = info["q_col"]
            for rq, rdq in checked:
                ax.plot(rq[:, c], rdq[:, c], color=SIMULATED_COLOR, lw=0.6, alpha=0.7)
            ax.plot(cyc["q"][:, c], cyc["dq"][:, c], color=DESIGNED_COLOR, lw=1.6)
            short = GROUP_SHORT.get(g, g)
            ax.set_title(f"{foot or ''} {short}".strip(), fontsize=9,
                         color=leg_color(foot, gait.feet) if foot else "k")
            ax.set_xlabel(f"$q$ {short} [rad]", fontsize=8)
            ax.set_ylabel(f"$\\dot q$ {short} [rad/s]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3, alpha=0.5)
    handles = [Line2D([], [], color=DESIGNED_COLOR, lw=1.6, label="designed orbit"),
               Line2D([], [], color=SIMULATED_COLOR, lw=0.8,
                      label=f"{run_label} ({len(checked)} run{'s' if len(checked) != 1 else ''})")]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=8,
               frameon=False)
    fig.suptitle(_title(gait, "designed vs " + run_label), fontsize=10)
    return fig


def _per_joint_figure(gait, cyc, values, what, unit, limits=None):
    rows = _group_rows(gait)
    infos = joint_info(gait)
    fig, axes = _new_figure(len(rows))
    feet = gait.feet
    for r, (g, idx) in enumerate(rows):
        ax = axes[r, 0]
        for j in idx:
            foot = infos[j]["foot"]
            ax.plot(cyc["t"], values[:, j], color=leg_color(foot, feet) if foot else None,
                    ls=leg_style(foot), lw=1.3, label=foot or infos[j]["name"])
        if limits is not None:
            lim = float(np.max(limits[idx]))
            ax.axhline(lim, color="k", lw=0.8, ls="-.", label=f"\u00b1limit ({lim:g} {unit})")
            ax.axhline(-lim, color="k", lw=0.8, ls="-.")
        _mark_domains(ax, gait, cyc, label_top=(r == 0))  # after the data: lines[i] is leg i
        ax.set_ylabel(f"{GROUP_LABELS.get(g, g)} {what} [{unit}]")
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[-1, 0].set_xlabel("time $t$ [s]")
    _fig_legend(fig, axes[0, 0])
    return fig


def _fig_legend(fig, ax, extra=()):
    """One legend above the panels: the lines of ``ax`` plus impact / lift-off markers."""
    handles, labels = ax.get_legend_handles_labels()
    handles = handles + list(extra) + _switch_legend_handles()
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 8),
               fontsize=7, frameon=False)


def joint_trajectories(gait, n_half=2):
    """Actuated joint angles vs time, one panel per joint group, one colour per leg."""
    cyc = _cycle(gait, n_half)
    cols = gait.actuated_q_columns()
    fig = _per_joint_figure(gait, cyc, cyc["q"][:, cols], "angle", "rad")
    fig.suptitle(_title(gait, "joint trajectories"), fontsize=10)
    return fig


def effort_limits(gait):
    """(nu,) torque limits [N m]: the solve's ``effort_limit`` (a number or one per motor), else 50."""
    return gait.solve.effort_limits(gait.layout.nu, DEFAULT_EFFORT_LIMIT)


def torques(gait, n_half=2):
    """Joint torques vs time per joint group, with the +-effort limit lines."""
    cyc = _cycle(gait, n_half)
    fig = _per_joint_figure(gait, cyc, cyc["u"], "torque", "N\u00b7m",
                            limits=effort_limits(gait))
    fig.suptitle(_title(gait, "joint torques"), fontsize=10)
    return fig


def contact_forces(gait, n_half=2):
    """Stance normal forces f_n and friction-cone usage |f_t| / (mu f_n) per leg."""
    cyc = _cycle(gait, n_half)
    fn, ratio = gait.normal_force_and_friction_ratio(cyc["lam"], cyc["stance"])
    mu = gait.solve.mu
    fig, axes = _new_figure(2, height_per_row=2.4)
    feet = gait.feet
    ax_n, ax_r = axes[0, 0], axes[1, 0]
    for i, foot in enumerate(feet):
        style = {"color": leg_color(foot, feet), "ls": leg_style(foot), "lw": 1.3, "label": foot}
        ax_n.plot(cyc["t"], fn[:, i], **style)
        ax_r.plot(cyc["t"], ratio[:, i] / mu, **style)
    ax_n.axhline(0.0, color="k", lw=0.6)
    ax_r.axhline(1.0, color="k", lw=0.8, ls="-.", label=f"friction cone ($\\mu$ = {mu:g})")
    _mark_domains(ax_n, gait, cyc)
    _mark_domains(ax_r, gait, cyc, label_top=False)
    ax_n.set_ylabel("normal force $f_n$ [N]")
    ax_r.set_ylabel("friction use $|f_t| / (\\mu f_n)$ [-]")
    ax_r.set_ylim(bottom=0.0, top=max(1.1, float(np.nan_to_num(np.nanmax(ratio / mu), nan=0))
                                      * 1.1 if np.any(np.isfinite(ratio)) else 1.1))
    ax_r.set_xlabel("time $t$ [s]")
    for ax in (ax_n, ax_r):
        ax.grid(True, lw=0.3, alpha=0.5)
    _fig_legend(fig, ax_n, ax_r.get_legend_handles_labels()[0][len(feet):])
    fig.suptitle(_title(gait, "contact forces (stance feet)"), fontsize=10)
    return fig


def footfall_diagram(gait, n_half=2):
    """Gait diagram: a bar per foot while it stands, over the full cycle."""
    cyc = _cycle(gait, n_half)
    feet = list(gait.feet)
    fig = Figure(figsize=(7.0, 0.5 * len(feet) + 1.6), layout="constrained")
    ax = fig.add_subplot()
    t, st = cyc["t"], cyc["stance"]
    for i, foot in enumerate(feet):
        y = len(feet) - 1 - i
        spans = []
        for s, e, _, _ in cyc["blocks"]:
            if st[s, i]:
                if spans and abs(spans[-1][1] - t[s]) < 1e-12:
                    spans[-1][1] = t[e - 1]
                else:
                    spans.append([t[s], t[e - 1]])
        ax.broken_barh([(a, b - a) for a, b in spans], (y - 0.35, 0.7),
                       facecolors=leg_color(foot, feet), edgecolor="k", lw=0.5, label=foot)
    _mark_domains(ax, gait, cyc)
    ax.set_yticks(range(len(feet)), feet[::-1])
    ax.set_ylim(-0.6, len(feet) - 0.4)
    ax.set_xlabel("time $t$ [s]")
    ax.set_ylabel("foot (bar = stance)")
    fig.legend(handles=_switch_legend_handles(), loc="outside lower center", ncols=2,
               fontsize=7, frameon=False)
    fig.suptitle(_title(gait, "footfall diagram"), fontsize=10)
    return fig


def body_states(gait, n_half=2):
    """Body height, roll, pitch and forward speed vs time."""
    cyc = _cycle(gait, n_half)
    t, q, dq = cyc["t"], cyc["q"], cyc["dq"]
    fig, axes = _new_figure(4, height_per_row=1.6)
    rows = [(q[:, 2], "height $z$ [m]"), (np.degrees(q[:, 5]), "roll [deg]"),
            (np.degrees(q[:, 4]), "pitch [deg]"), (dq[:, 0], "forward speed $\\dot x$ [m/s]")]
    for r, (val, label) in enumerate(rows):
        ax = axes[r, 0]
        ax.plot(t, val, color="k", lw=1.3, label="designed" if r == 3 else None)
        _mark_domains(ax, gait, cyc, label_top=(r == 0))
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.ticklabel_format(axis="y", useOffset=False)
        refs = [val] if r < 3 else [val, gait.solve.speed, gait.mean_speed]
        _min_span(ax, np.concatenate([np.ravel(x) for x in refs]),
                  (0.01, 0.5, 0.5, 0.05)[r])
    ax = axes[3, 0]
    ax.axhline(gait.solve.speed, color=DESIGNED_COLOR, ls="--", lw=1.0,
               label=f"target {gait.solve.speed:.3g} m/s")
    ax.axhline(gait.mean_speed, color="#1f77b4", ls=":", lw=1.2,
               label=f"mean {gait.mean_speed:.3g} m/s")
    ax.set_xlabel("time $t$ [s]")
    _fig_legend(fig, ax)
    fig.suptitle(_title(gait, "body states"), fontsize=10)
    return fig


# ---------------------------------------------------------------------- files
def all_figures(gait, runs=None, n_half=2):
    """{file stem: Figure} of every figure :func:`save_all` writes."""
    figs = dict(phase_portraits(gait, n_half))
    figs["joints"] = joint_trajectories(gait, n_half)
    figs["torques"] = torques(gait, n_half)
    figs["contact_forces"] = contact_forces(gait, n_half)
    figs["footfall"] = footfall_diagram(gait, n_half)
    figs["body"] = body_states(gait, n_half)
    if runs:
        figs["compare_phase"] = compare_phase_portraits(gait, runs, n_half)
    return figs


def save_figure(fig, path, fmt=None, dpi=150):
    """Save ``fig`` atomically (temporary file in the same folder, then ``os.replace``)."""
    path = Path(path)
    fmt = fmt or path.suffix.lstrip(".")
    atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi))
    return path


def save_all(gait, outdir, fmt="png", runs=None, n_half=2, dpi=150, figures=None):
    """Write every figure to ``outdir`` as ``<stem>.<fmt>``; returns the paths in order.

    Stems: ``phase_<foot>_<group>`` per actuated joint (e.g. ``phase_FL_hip_roll``), ``joints``,
    ``torques``, ``contact_forces``, ``footfall``, ``body``, and ``compare_phase`` when
    ``runs`` (simulated ``(q, dq)`` pairs) are given.  ``figures`` ({stem: Figure}, already
    drawn) are written instead of :func:`all_figures`.
    """
    if fmt not in FORMATS:
        raise QuadhzdError(f"fmt: {fmt!r} is not supported (choose one of "
                           f"{', '.join(FORMATS)})")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = []
    if figures is None:
        figures = all_figures(gait, runs, n_half)
    for stem, fig in figures.items():
        paths.append(save_figure(fig, outdir / f"{stem}.{fmt}", fmt, dpi))
    return paths


def convergence_plots(g, runs, outdir, n_steps):
    """Phase portraits of each closed-loop run against the design ``g`` (a Gait), and the
    section error per half cycle (PNG files in ``outdir``; their paths).  ``runs``: the
    recorded check runs of :func:`quadhzd.stability.gait_stability.stabilize` (``record=True``),
    or any objects with ``push``, ``errors``, ``q`` and ``dq``."""
    outdir = Path(outdir)
    paths = []
    for run in runs:
        if run.q is None:
            continue
        label = f"push {100 * run.push:g} %"
        fig = compare_phase_portraits(g, [(run.q, run.dq)],
                                      run_label=f"{label}, {len(run.errors) - 1} half cycles")
        paths.append(save_figure(fig, outdir / f"{g.gait}_phase_push{100 * run.push:g}.png"))
    paths.append(save_figure(convergence(g, runs, n_steps), outdir / f"{g.gait}_convergence.png"))
    return paths


def convergence(g, runs, n_steps):
    """The section error per half cycle of each run (objects with ``push`` and ``errors``, e.g.
    the check runs of :func:`quadhzd.stability.gait_stability.stabilize`) of the gait ``g``."""
    fig = Figure(figsize=(6, 3.2), layout="constrained")
    ax = fig.subplots()
    for run in runs:
        e = np.asarray(run.errors)
        ax.semilogy(np.arange(e.size), np.maximum(e, 1e-16), "o-", ms=3,
                    label=f"push {100 * run.push:g} %")
    ax.set_xlabel("half cycle")
    ax.set_ylabel("|x_k - x*| (reduced)")
    ax.grid(True, lw=0.3)
    if runs:
        ax.legend()
    ax.set_title(f"{g.gait}: convergence to the fixed point ({n_steps} half cycles)")
    return fig


def spectrum(eigs, target=None, title="spectrum of the Poincare map"):
    """Eigenvalues in the complex plane against the unit circle (and the circle of radius
    ``target`` when given); ``eigs`` maps a label to an array of eigenvalues."""
    fig = Figure(figsize=(4.6, 4.2), layout="constrained")
    ax = fig.subplots()
    th = np.linspace(0.0, 2 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), color="k", lw=0.8, label="unit circle")
    if target is not None:
        ax.plot(target * np.cos(th), target * np.sin(th), color="k", lw=0.8, ls="--",
                label=f"target {target:g}")
    markers = ["x", "o", "+", "s"]
    for k, (label, eig) in enumerate(eigs.items()):
        e = np.asarray(eig, complex).ravel()
        rho = float(np.max(np.abs(e))) if e.size else float("nan")
        ax.plot(e.real, e.imag, markers[k % len(markers)], ls="none", ms=5,
                mfc="none" if markers[k % len(markers)] in "os" else None,
                label=f"{label} (spectral radius {rho:.3g})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.axhline(0.0, color="0.7", lw=0.5)
    ax.axvline(0.0, color="0.7", lw=0.5)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title, fontsize=10)
    return fig
