"""A GIF of a gait: a 3-D stick figure over a few half cycles (matplotlib + PillowWriter).

Headless (an Agg canvas, no pyplot).  The robot only needs two methods (duck typing):
``segments(q) -> (S, 2, 3)`` world-frame line segments (body outline, then the legs) and
``foot_positions(q) -> (F, 3)`` in ``gait.feet`` order; :func:`quadhzd.model.robot.load_robot`
provides both.  Standing feet get a contact marker (triangle for left legs, inverted triangle
for right legs, as in the paper's Fig. 4), coloured per leg as in :mod:`quadhzd.viz.plots`.
"""

from pathlib import Path

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from ..errors import QuadhzdError
from ..io.files import atomic_write
from .plots import leg_color


def sample_cycle(gait, half_cycles, fps):
    """Frame times and (interpolated q, stance, domain label) for ``half_cycles`` half cycles."""
    t, q, _, _, _, dom = gait.full_cycle(half_cycles)
    stance = gait.full_cycle_stance(half_cycles)
    k = gait.t.size
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    ts = t[0] + np.arange(n) / fps
    idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
    span = t[idx + 1] - t[idx]
    w = np.where(span > 0, (ts - t[idx]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    qs = (1 - w) * q[idx] + w * q[idx + 1]
    names = []
    for i in idx:
        d = gait.cycle.domains[dom[i]].name
        names.append(d + ("\u2032" if (i // k) % 2 else ""))
    return ts, qs, stance[idx], names


def _check_robot(robot, q, n_feet):
    try:
        segs = np.asarray(robot.segments(q), dtype=float)
        feet = np.asarray(robot.foot_positions(q), dtype=float)
    except AttributeError as exc:
        raise QuadhzdError(f"robot: needs segments(q) and foot_positions(q) ({exc})") from None
    if segs.ndim != 3 or segs.shape[1:] != (2, 3):
        raise QuadhzdError(f"robot: segments(q) returned shape {segs.shape}, expected (S, 2, 3)")
    if feet.shape != (n_feet, 3):
        raise QuadhzdError(f"robot: foot_positions(q) returned shape {feet.shape}, expected "
                           f"({n_feet}, 3)")
    return segs, feet


def _segment_colors(n_seg, feet):
    """Body outline (first 4) in black, then equal blocks per leg in ``feet`` order."""
    n_leg = n_seg - 4
    if n_seg > 4 and n_leg % len(feet) == 0:
        per = n_leg // len(feet)
        return ["0.15"] * 4 + [leg_color(f, feet) for f in feet for _ in range(per)]
    return ["0.15"] * n_seg


def animate(gait, robot, path, half_cycles=4, fps=25, dpi=80, follow=True, size=(6.0, 4.5)):
    """Write a GIF of ``half_cycles`` half cycles of ``gait`` to ``path`` (atomically).

    ``follow`` keeps the camera on the body (the ground grid shows the progress); otherwise the
    view spans the whole motion.  Returns the path.
    """
    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise QuadhzdError(f"{path}: the animation is written as a GIF; use a .gif file name")
    if int(half_cycles) < 1 or not fps > 0:
        raise QuadhzdError(f"half_cycles ({half_cycles}) must be >= 1 and fps ({fps}) > 0")
    feet = gait.feet
    ts, qs, stance, names = sample_cycle(gait, int(half_cycles), float(fps))
    segs0, _ = _check_robot(robot, qs[0], len(feet))
    all_segs = [np.asarray(robot.segments(q), float) for q in qs]
    all_feet = [np.asarray(robot.foot_positions(q), float) for q in qs]
    pts = np.concatenate([s.reshape(-1, 3) for s in all_segs])

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    half_x, half_y = 0.75, 0.55
    x_lo, x_hi = pts[:, 0].min() - half_x, pts[:, 0].max() + half_x
    y_lo, y_hi = min(pts[:, 1].min(), -half_y), max(pts[:, 1].max(), half_y)
    z_hi = max(0.6, float(pts[:, 2].max()) + 0.1)
    ax.add_collection3d(Poly3DCollection(
        [[(x_lo, y_lo, 0), (x_hi, y_lo, 0), (x_hi, y_hi, 0), (x_lo, y_hi, 0)]],
        facecolor="#d9d2c3", edgecolor="none", alpha=0.5))
    grid = [[(x, y_lo, 0), (x, y_hi, 0)] for x in np.arange(np.floor(x_lo * 4) / 4, x_hi, 0.25)]
    grid += [[(x_lo, y, 0), (x_hi, y, 0)] for y in np.arange(np.floor(y_lo * 4) / 4, y_hi, 0.25)]
    ax.add_collection3d(Line3DCollection(grid, colors="0.6", linewidths=0.4))
    sticks = Line3DCollection(segs0, colors=_segment_colors(len(segs0), feet), linewidths=2.2)
    ax.add_collection3d(sticks)
    markers = []
    for _i, f in enumerate(feet):
        left = f.upper().endswith("L") or "left" in f.lower()
        (m,) = ax.plot([0], [0], [0], ls="none", marker="^" if left else "v", ms=8,
                       color=leg_color(f, feet), mec="k", mew=0.6)
        markers.append(m)
    title = fig.text(0.5, 0.97, "", ha="center", va="top", fontsize=9)
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.set_zlabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=18, azim=-60)
    span_x = 2 * half_x if follow else x_hi - x_lo
    ax.set_box_aspect((span_x, y_hi - y_lo, z_hi), zoom=1.2 if follow else 1.0)
    handles = [Line2D([], [], ls="none", marker="^" if f.upper().endswith("L") else "v",
                      color=leg_color(f, feet), mec="k", label=f"{f} contact") for f in feet]
    fig.legend(handles=handles, loc="lower center", ncols=len(feet), fontsize=7, frameon=False)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=1.0)

    def draw(n):
        sticks.set_segments(all_segs[n])
        for i, m in enumerate(markers):
            p = all_feet[n][i]
            m.set_data_3d([p[0]], [p[1]], [max(p[2], 0.0)])
            m.set_visible(bool(stance[n, i]))
        xb = float(qs[n, 0])
        if follow:
            ax.set_xlim(xb - half_x, xb + half_x)
        else:
            ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_zlim(0.0, z_hi)
        title.set_text(f"{gait.robot} {gait.gait}   t = {ts[n]:.2f} s   {names[n]}")

    def write(tmp):
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi):
            for n in range(len(ts)):
                draw(n)
                writer.grab_frame()

    atomic_write(path, write, suffix=".tmp.gif", by_name=True)
    return path
