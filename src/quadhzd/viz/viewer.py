"""A 3-D viewer of a gait in the browser: Pinocchio's MeshCat visualizer, saved as one HTML page.

::

    from quadhzd.viz import show
    show(Gait.load("gaits/vision60_trot.npz"))        # the last line of a notebook cell
    page("gaits/vision60_trot.npz").save("trot.html")  # a page that opens without a server

The robot is drawn from its URDF (:func:`quadhzd.model.visual.meshcat_robot`: meshes where the
URDF has them, its boxes, cylinders and spheres otherwise) and played by a MeshCat animation,
whose panel (top right, "Animations") has play, pause and the time slider.  Contact forces are
arrows at the stance feet (:data:`WEIGHT_LENGTH` metres for the robot's weight); the swing
feet's paths are lines in each leg's colour (:data:`quadhzd.viz.plots.LEG_COLORS`).

What is played: the designed gait, ``half_cycles`` half cycles (the odd ones mirrored, as
:meth:`~quadhzd.io.gaitfile.Gait.full_cycle` gives them); or ``run``, a run's log (any object
with ``t`` and ``q``, such as the :class:`~quadhzd.playback.PlaybackResult` of a MuJoCo
playback), which has no contact forces: its page has the robot and the swing paths (a foot
higher than :data:`SWING_HEIGHT`), no arrows.  A library (a
:class:`~quadhzd.library.Library`) gives one entry per solved gait, picked from a list on the
page.

The page is MeshCat's viewer (its JavaScript, from the ``meshcat`` package) with the scene's
commands embedded: no server, no network.  :class:`SceneRecorder` is the MeshCat window that
records them, keeping the scene in memory instead of sending it to a server.
"""

from __future__ import annotations

import base64
import html as html_lib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OptionsError, QuadhzdError
from ..io.files import atomic_write
from ..io.gaitfile import Gait
from ..model.visual import meshcat_robot

WEIGHT_LENGTH = 0.3  # [m] arrow length of a force equal to the robot's weight
SWING_HEIGHT = 0.005  # [m] a played-back foot above this height is swinging
PATH_RATE = 200.0  # [Hz] samples of the swing-foot paths
MAX_FRAMES = 20000  # animation frames of one entry (fps x seconds)
_G = 9.81


def _meshcat():
    import warnings

    try:
        with warnings.catch_warnings():  # its server module imports pyzmq's deprecated ioloop
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401  (imports IPython, zmq, PIL: only when a page is made)
        import meshcat.animation
        import meshcat.geometry
        import meshcat.servers.tree
        import meshcat.transformations
    except ImportError as exc:
        raise QuadhzdError(f"the 3-D viewer needs meshcat ({exc}); install it with "
                           "pip install 'quadhzd[viz]'") from None
    return meshcat


class SceneRecorder:
    """A MeshCat window (what ``meshcat.Visualizer(window=...)`` sends to) that records the scene.

    It keeps the last object, transform and properties of every path in MeshCat's own scene
    tree (as its server does), the last animation, and turns them into the page's commands.
    """

    def __init__(self):
        mc = _meshcat()
        self.tree = mc.servers.tree.SceneTree()
        self.animation = None

    def send(self, command):
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        kind = data["type"]
        packed = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = packed
            return
        node = find_node(self.tree, [p for p in data["path"].split("/") if p])
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "delete":
            node.clear()
            node.object, node.transform, node.properties = None, None, []
        else:
            raise QuadhzdError(f"viewer: MeshCat command {kind!r} cannot be recorded in a static page")

    def commands(self) -> list:
        """The recorded commands, msgpack bytes, in the order the page runs them: objects,
        properties and transforms path by path, the animation last."""
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out


@dataclass
class Entry:
    """One gait as played on the page (frames at ``fps``, paths at :data:`PATH_RATE`)."""

    key: str  # scene path component
    title: str
    robot: object = field(repr=False)
    t: np.ndarray = field(repr=False)  # (N,) frame times [s] from 0
    q: np.ndarray = field(repr=False)  # (N, nq)
    feet: list = field(default_factory=list)
    forces: np.ndarray | None = field(default=None, repr=False)  # (N, F, 3) world frame [N]
    contact: np.ndarray | None = field(default=None, repr=False)  # (N, F) stance feet
    path_q: np.ndarray | None = field(default=None, repr=False)  # (P, nq) dense, for the paths
    path_swing: np.ndarray | None = field(default=None, repr=False)  # (P, F) or None: by height
    note: str = ""


@dataclass
class Page:
    """A self-contained HTML page of a MeshCat scene.  In a notebook it shows itself (an iframe);
    :meth:`save` writes it (atomically)."""

    html: str = field(repr=False)
    title: str
    entries: list  # entry titles, in the page's pick order
    links: list  # scene paths of the robots' visual links (first entry)
    height: int = 480  # [px] in a notebook

    def save(self, path):
        path = Path(path)
        atomic_write(path, lambda fh: fh.write(self.html.encode("utf-8")))
        return path

    def _repr_html_(self):
        doc = self.html.replace("&", "&amp;").replace('"', "&quot;")
        return (f'<div style="height: {int(self.height)}px; width: 100%; resize: both; overflow: hidden">'
                f'<iframe srcdoc="{doc}" style="width: 100%; height: 100%; border: none"></iframe></div>')


# ----------------------------------------------------------------------------- sampling
def _interp_rows(t, values, ts):
    """``values`` (rows at the sorted times ``t``, repeated times allowed) at the times ``ts``:
    linear within a row interval, the later row at a repeated time."""
    idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
    span = t[idx + 1] - t[idx]
    w = np.where(span > 0, (ts - t[idx]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))
    return (1 - w) * values[idx] + w * values[idx + 1], idx


def _frame_times(duration, rate):
    n = int(np.floor(duration * rate + 1e-9)) + 1
    if n > MAX_FRAMES:
        raise QuadhzdError(f"viewer: {n} frames at {rate:g} per second (at most {MAX_FRAMES}); "
                           "show fewer half cycles or seconds, or a lower fps")
    return np.arange(n) / rate


def _check_count(name, value, low, high):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise OptionsError(name, f"{name}: expected an integer from {low} to {high}, got {value!r}")
    return int(value)


def designed_entry(gait, robot, *, half_cycles=4, fps=30, key="gait", title=None):
    """The designed gait, ``half_cycles`` half cycles, as an :class:`Entry`."""
    half_cycles = _check_count("half_cycles", half_cycles, 1, 1000)
    fps = _check_count("fps", fps, 1, 1000)
    t, q, _, _, lam, _ = gait.full_cycle(half_cycles)
    stance = gait.full_cycle_stance(half_cycles).astype(float)
    t = t - t[0]
    ts = _frame_times(t[-1], fps)
    qs, _ = _interp_rows(t, q, ts)
    lam = lam.reshape(len(lam), -1, 3)
    forces, _ = _interp_rows(t, lam, ts)
    contact, _ = _interp_rows(t, stance, ts)
    dense = _frame_times(t[-1], PATH_RATE)
    path_q, _ = _interp_rows(t, q, dense)
    path_swing, _ = _interp_rows(t, stance, dense)
    title = title or f"{gait.robot} {gait.gait}, designed, {gait.mean_speed:.2f} m/s"
    return Entry(key=key, title=title, robot=robot, t=ts, q=qs, feet=list(gait.feet), forces=forces,
                 contact=contact > 0.5, path_q=path_q, path_swing=path_swing < 0.5)


def run_entry(gait, robot, run, *, fps=30, key="gait", title=None):
    """A run's log (``run.t``, ``run.q``: e.g. a :class:`~quadhzd.playback.PlaybackResult`) as an
    :class:`Entry`, without contact forces."""
    fps = _check_count("fps", fps, 1, 1000)
    t = np.asarray(run.t, float).ravel()
    q = np.asarray(run.q, float)
    if t.size < 2 or q.shape != (t.size, robot.nq) or not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise QuadhzdError(f"run: expected t (N >= 2 finite times) and q (N x {robot.nq}), got t of "
                           f"{t.size} and q of shape {q.shape}")
    t = t - t[0]
    ts = _frame_times(t[-1], fps)
    qs, _ = _interp_rows(t, q, ts)
    path_q, _ = _interp_rows(t, q, _frame_times(t[-1], PATH_RATE))
    if title is None:
        law = getattr(run, "controller", None)
        survived = getattr(run, "survived", None)
        status = ("" if survived is None else f" (survived {run.t_end:.2f} s)" if survived
                  else f" (fell at {run.fall_time:.2f} s: {run.fall_reason})")
        title = f"{gait.robot} {gait.gait}, " + (f"{law} in MuJoCo" if law else "a run") + status
    return Entry(key=key, title=title, robot=robot, t=ts, q=qs, feet=list(gait.feet), path_q=path_q,
                 note="no contact forces: a run's log has none")


# ----------------------------------------------------------------------------- scene
def _hex(color) -> int:
    from matplotlib.colors import to_hex

    return int(to_hex(color)[1:], 16)


def _arrow():
    """An arrow of length 1 along its local z (shaft and head), for a force."""
    import meshcat.geometry as mg
    import meshcat.transformations as tf

    up = tf.rotation_matrix(np.pi / 2, [1, 0, 0])  # MeshCat cylinders lie along y: turn to z
    shaft = tf.translation_matrix([0, 0, 0.4]) @ up
    head = tf.translation_matrix([0, 0, 0.9]) @ up
    return ((mg.Cylinder(0.8, 0.012), shaft), (mg.Cylinder(0.2, radiusTop=0.0, radiusBottom=0.03), head))


def _rotation_to(v):
    """A rotation matrix taking z to the unit vector ``v``."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, v))
    axis = np.cross(z, v)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _swing_segments(points, swing):
    """(3, 2M) float32 segment ends of the consecutive samples where the foot swings."""
    both = swing[:-1] & swing[1:]
    a, b = points[:-1][both], points[1:][both]
    seg = np.empty((2 * len(a), 3), dtype=np.float32)
    seg[0::2], seg[1::2] = a, b
    return seg.T


def _add_entry(vis, entry, anim):
    """Draw ``entry`` under ``/meshcat/<key>``: the robot, its force arrows and swing paths, and
    its frames in ``anim``.  Returns the scene paths of its visual links."""
    import meshcat.geometry as mg

    from .plots import leg_color  # matplotlib (its colors): only when a robot is drawn

    robot = entry.robot
    viz, links = meshcat_robot(robot, vis, f"{entry.key}/robot")
    for i, q in enumerate(entry.q):
        with anim.at_frame(vis, i) as frame:
            viz.viewer = frame
            viz.display(q)
    viz.viewer = vis
    viz.display(entry.q[0])  # the still pose before the animation starts

    feet = entry.feet
    weight = robot.mass * _G
    if entry.forces is not None:
        at = np.array([robot.foot_positions(q) for q in entry.q])  # (N, F, 3)
        for j, foot in enumerate(feet):
            node = vis[f"{entry.key}/forces/{foot}"]
            material = mg.MeshPhongMaterial(color=_hex(leg_color(foot, feet)))
            for name, (geometry, placement) in zip(("shaft", "head"), _arrow()):
                node[name].set_object(geometry, material)
                node[name].set_transform(placement)
            for i in range(len(entry.t)):
                f = entry.forces[i, j]
                norm = float(np.linalg.norm(f))
                on = entry.contact[i, j] and norm > 1e-3 * weight
                pose = np.eye(4)
                pose[:3, 3] = at[i, j]
                if on:
                    pose[:3, :3] = _rotation_to(f / norm)
                with anim.at_frame(vis, i) as frame:
                    frame[f"{entry.key}/forces/{foot}"].set_transform(pose)
                    length = WEIGHT_LENGTH * norm / weight if on else 1e-4
                    width = 1.0 if on else 1e-4
                    frame[f"{entry.key}/forces/{foot}"].set_property("scale", "vector3", [width, width, length])
    pts = np.array([robot.foot_positions(q) for q in entry.path_q])  # (P, F, 3)
    for j, foot in enumerate(feet):
        swing = entry.path_swing[:, j] if entry.path_swing is not None else pts[:, j, 2] > SWING_HEIGHT
        seg = _swing_segments(pts[:, j], swing)
        if seg.shape[1]:
            vis[f"{entry.key}/paths/{foot}"].set_object(mg.LineSegments(
                mg.PointsGeometry(seg), mg.LineBasicMaterial(color=_hex(leg_color(foot, feet)), linewidth=2)))
    return links


def _key(text, used):
    key = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "entry"
    base, n = key, 2
    while key in used:
        key, n = f"{base}_{n}", n + 1
    used.add(key)
    return key


def build_page(entries, title, *, fps=30):
    """A :class:`Page` of the :class:`Entry` list ``entries`` (the first one shown)."""
    mc = _meshcat()
    if not entries:
        raise QuadhzdError("viewer: nothing to show (no entries)")
    rec = SceneRecorder()
    vis = mc.Visualizer(window=rec)
    anim = mc.animation.Animation(default_framerate=fps)
    links = []
    for n, entry in enumerate(entries):
        got = _add_entry(vis, entry, anim)
        links = links or got
        if n:
            vis[entry.key].set_property("visible", False)
    # the default camera beside the robot's path, to its right, ahead and above, at a distance
    # in proportion to its standing height; MeshCat's camera position is (x, z, -y)
    first = entries[0]
    start, end = first.q[0, :3], first.q[-1, :3]
    vis["/Cameras/default"].set_transform(mc.transformations.translation_matrix(
        [(start[0] + end[0]) / 2, (start[1] + end[1]) / 2, 0.0]))
    h = first.robot.standing_height
    vis["/Cameras/default/rotated/<object>"].set_property("position", [2.4 * h, 1.8 * h, 3.8 * h])
    vis.set_animation(anim, play=True, repetitions=1000)
    page_html = _html(rec.commands(), title, entries)
    return Page(html=page_html, title=title, entries=[e.title for e in entries], links=links)


def _html(commands, title, entries):
    import meshcat

    js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
    blobs = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    keys = json.dumps([e.key for e in entries])
    esc = html_lib.escape
    items = "".join(f'<li><a href="#" onclick="quadhzdPick({i}); return false;">{esc(e.title)}</a></li>'
                    for i, e in enumerate(entries))
    notes = sorted({e.note for e in entries if e.note})
    arrows = (f"arrows: contact forces ({WEIGHT_LENGTH:g} m = the robot's weight); "
              if any(e.forces is not None for e in entries) else "")
    legend = (f"<b>{esc(title)}</b><br>{arrows}lines: swing-foot paths; time slider: Animations, top right"
              + "".join(f"<br>{esc(n)}" for n in notes))
    pick = f"<ol id='quadhzd-entries'>{items}</ol>" if len(entries) > 1 else f"<br>{esc(entries[0].title)}"
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{esc(title)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#quadhzd-legend {{ position: absolute; left: 8px; top: 8px; max-width: 45vw; max-height: 90vh; overflow: auto;
  font: 12px sans-serif; background: rgba(255, 255, 255, 0.85); padding: 6px 8px; border-radius: 4px; }}
#quadhzd-entries {{ margin: 4px 0 0 0; padding-left: 20px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="quadhzd-legend">{legend}{pick}</div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var quadhzdEntries = {keys};
(function () {{
  var blobs = {blobs};
  for (var i = 0; i < blobs.length; i++) {{
    var s = atob(blobs[i]), b = new Uint8Array(s.length);
    for (var k = 0; k < s.length; k++) b[k] = s.charCodeAt(k);
    viewer.handle_command_bytearray(b);
  }}
}})();
viewer.gui.open();
function quadhzdPick(n) {{
  for (var i = 0; i < quadhzdEntries.length; i++)
    viewer.set_property(["meshcat", quadhzdEntries[i]], "visible", i === n);
  viewer.set_dirty();
}}
</script>
</body>
</html>
"""


# ----------------------------------------------------------------------------- public
def _library_entries(lib, robot, half_cycles, fps):
    from ..model.robot import load_robot  # Pinocchio: only when a robot is loaded

    rows = lib.entries()
    if not rows:
        raise QuadhzdError(f"{lib.directory}: the library has no solved entry to show")
    several = len({r["robot"] for r in rows}) > 1
    robots, entries, used = {}, [], set()
    for row in rows:
        gait = lib.load(row)
        rb = robot or robots.get(gait.robot) or robots.setdefault(gait.robot, load_robot(gait.robot))
        title = f"{row['gait']} {row['speed']:.3g} m/s" + (f" ({row['robot']})" if several else "")
        key = _key(f"{row['robot']}_{row['gait']}_{row['speed']:g}", used)
        entries.append(designed_entry(gait, rb, half_cycles=half_cycles, fps=fps, key=key, title=title))
    return entries, f"gait library {lib.directory.resolve().name}"


def page(source, robot=None, *, run=None, half_cycles=4, fps=30) -> Page:
    """The viewer page of ``source``: a :class:`~quadhzd.io.gaitfile.Gait`, a gait file, or a
    :class:`~quadhzd.library.Library` (one entry per solved gait, picked from a list on the page).

    A result of the public API (:func:`quadhzd.optimize`, :func:`quadhzd.stabilize`) stands
    for its ``gait``, a :func:`quadhzd.playback` result as ``run`` for its run.
    ``robot`` defaults to the gait's own (:func:`quadhzd.model.robot.load_robot`).  The designed
    gait is played for ``half_cycles`` half cycles, or ``run`` (a run's log with ``t`` and ``q``,
    e.g. ``playback(gait, robot, seconds=4, controller="vc")``) instead.
    """
    from ..model.robot import load_robot  # Pinocchio: only when a robot is loaded

    if hasattr(source, "entries") and hasattr(source, "load") and hasattr(source, "directory"):
        if run is not None:
            raise QuadhzdError("run: a run plays one gait, not a library")
        entries, title = _library_entries(source, robot, half_cycles, fps)
    else:
        # a public API result (quadhzd.optimize, stabilize, ...) shows its gait; a playback
        # result passed as ``run`` its run
        if not isinstance(source, (Gait, str, os.PathLike)) and isinstance(
                getattr(source, "gait", None), Gait):
            source = source.gait
        if run is not None and not hasattr(run, "t") and hasattr(getattr(run, "run", None), "t"):
            run = run.run
        gait = source if isinstance(source, Gait) else Gait.load(source)
        robot = robot or load_robot(gait.robot)
        entry = (designed_entry(gait, robot, half_cycles=half_cycles, fps=fps) if run is None
                 else run_entry(gait, robot, run, fps=fps))
        entries, title = [entry], f"quadhzd: {entry.title}"
    return build_page(entries, title, fps=fps)


def show(source, robot=None, *, height=480, **kwargs) -> Page:
    """:func:`page` for a notebook: the last line of a cell shows it (an iframe of ``height``
    pixels); keyword arguments as :func:`page`."""
    p = page(source, robot, **kwargs)
    p.height = int(height)
    return p


def write_page(source, path, robot=None, **kwargs) -> Page:
    """:func:`page`, saved to ``path`` (a temporary file, then a rename)."""
    p = page(source, robot, **kwargs)
    p.save(path)
    return p
