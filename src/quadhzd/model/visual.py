"""The robot's looks: the visual geometry of its URDF, drawn by Pinocchio's MeshCat visualizer.

:func:`meshcat_robot` loads the URDF's ``<visual>`` elements (meshes where it has them, found
next to the URDF, in its parent folders or in example-robot-data; its boxes, cylinders and
spheres otherwise) into a MeshCat scene under ``/meshcat/<root>`` and returns the
:class:`pinocchio.visualize.MeshcatVisualizer` that places them: ``display(q)`` with our ``q``
(the model's own coordinates).  The viewer pages of :mod:`quadhzd.viz.viewer` use it.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import QuadhzdError, RobotModelError


def visual_model(robot):
    """Pinocchio's :class:`GeometryModel` of the ``<visual>`` elements of ``robot``'s URDF."""
    import pinocchio as pin

    from .robot import _prepare_urdf, example_robot_data_dir  # Pinocchio: only to draw a robot

    path = Path(robot.urdf_path)
    dirs = [str(p) for p in [path.parent, *list(path.parents)[:3]]]
    try:
        dirs.append(str(example_robot_data_dir().parent.parent))  # package://example-robot-data/...
    except QuadhzdError:
        pass
    try:
        return pin.buildGeomFromUrdfString(robot.model, _prepare_urdf(path), pin.GeometryType.VISUAL,
                                           package_dirs=dirs)
    except (ValueError, RuntimeError) as exc:  # e.g. a mesh that is not there
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotModelError(f"{path}: cannot load the URDF's visual geometry ({msg})") from None


def meshcat_robot(robot, viewer, root):
    """(visualizer, link paths): ``robot``'s visuals loaded into the ``meshcat.Visualizer``
    ``viewer`` under ``root``; the paths are the scene paths of its visual links."""
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    viz = MeshcatVisualizer(robot.model, None, visual_model(robot))
    viz.initViewer(viewer=viewer)
    viz.loadViewerModel(rootNodeName=root)
    links = [viewer[viz.getViewerNodeName(g, pin.GeometryType.VISUAL)].path.lower()
             for g in viz.visual_model.geometryObjects]
    return viz, links
