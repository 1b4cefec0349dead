"""Pictures of a gait library (matplotlib, object-oriented API, headless): from the rows of its
index table (:mod:`quadhzd.library.index`), so viz needs nothing of the library package.

:func:`library_figure`: cost of transport against speed per gait (which gait is cheapest at
which speed), solve time against speed, and the spectral radius after stabilization against
speed (empty, with a note, when no entry was stabilized).  Failed entries are marked with a cross on the speed axis.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from ..errors import QuadhzdError
from .plots import FORMATS, save_figure

GAIT_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2"]


def _series(rows):
    """{(robot, gait): rows sorted by speed}."""
    out = {}
    for r in rows:
        out.setdefault((r["robot"], r["gait"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["speed"]) for k, v in sorted(out.items())}


def library_figure(rows, title=None) -> Figure:
    series = _series(rows)
    robots = {k[0] for k in series}
    stabilized = any(r.get("rho") is not None for r in rows)
    fig = Figure(figsize=(12.6, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    for i, ((robot, gait), rs) in enumerate(series.items()):
        color = GAIT_COLORS[i % len(GAIT_COLORS)]
        label = gait if len(robots) == 1 else f"{robot} {gait}"
        ok = [r for r in rs if r["status"] == "ok"]
        bad = [r["speed"] for r in rs if r["status"] != "ok"]
        for ax, key in zip(axes, ("cost_of_transport", "solve_time", "rho")):
            pts = [(r["speed"], r[key]) for r in ok if r.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts), "o-", color=color, label=label, ms=4)
            if bad:
                ax.plot(bad, [0.0] * len(bad), "x", color=color, ms=7, clip_on=False,
                        label=f"{label} failed")
    labels = (("cost of transport (mechanical)", "cost of transport per gait"),
              ("solve time [s]", "solve time"), ("spectral radius rho", "after stabilization"))
    for ax, (ylabel, name) in zip(axes, labels):
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel(ylabel)
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.0)
    if stabilized:
        axes[2].axhline(1.0, color="k", lw=0.8, ls="--")
    else:
        axes[2].text(0.5, 0.5, "no entry stabilized\n(library build --stabilize)", ha="center",
                     va="center", transform=axes[2].transAxes, color="0.4")
    if series:
        axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_library_figure(rows, path, fmt=None, title=None, dpi=150):
    """Write :func:`library_figure` to ``path`` (atomically); returns the path."""
    path = Path(path)
    fmt = fmt or path.suffix.lstrip(".") or "png"
    if fmt not in FORMATS:
        raise QuadhzdError(f"fmt: {fmt!r} is not supported (choose one of {', '.join(FORMATS)})")
    if not rows:
        raise QuadhzdError("rows: the library has no entries to plot")
    return save_figure(library_figure(rows, title), path, fmt, dpi)
