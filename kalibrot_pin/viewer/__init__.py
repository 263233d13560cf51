"""3-D view of a calibration in meshcat: nominal and calibrated robots, measured points.

A scene holds two robots under two root nodes, ``/meshcat/nominal`` (grey,
semi-transparent) and ``/meshcat/calibrated`` (solid orange), plus, under
``/meshcat/measurements``, the measured points (green), the points the calibrated model
predicts (purple), red error segments between them and a triad for the measurement
frame. With several configurations the robots step through them as a meshcat
animation (the "Animations" folder of the page's controls plays it or scrubs through it).

A robot is either a :class:`~kalibrot_pin.model.dh.DHModel`, drawn with simple geometry
(cylinders between the DH frame origins, one cylinder per revolute joint axis, a box
per prismatic joint), or a ``(pinocchio.Model, pinocchio.GeometryModel)`` pair, e.g.
from ``pinocchio.buildModelsFromUrdf(path, package_dirs=..., geometry_types=VISUAL)``;
any object with ``model`` and ``visual_model`` attributes (a ``RobotWrapper``) works too.
Meshes are sent as triangle soups (the collision BVH Pinocchio loaded), because meshcat
ignores the colour of a ``.dae`` file: that is how both robots get their own colour.

The scene is built in process, without a server: :meth:`CalibrationScene.html` writes a
self-contained page (three.js and the meshes inlined, works offline), and
:meth:`CalibrationScene.serve` starts a meshcat server and replays the scene into it.

Frames: the robots' world frame is the scene frame. Measured and predicted points are
given in the **measurement frame**, whose pose in the world frame is
``measurement_frame`` (``T_world_measurement``, identity by default, i.e. when the
models' base transforms are already expressed in the measurement frame).
"""

from __future__ import annotations

from kalibrot_pin.viewer._calibration import CalibratedSetup, calibration_scene
from kalibrot_pin.viewer._geometry import SceneRobot, urdf_scene_robots
from kalibrot_pin.viewer._scene import CalibrationScene, LiveViewer
from kalibrot_pin.viewer._show import show_calibration, start_viewer, static_html, write_static_html
from kalibrot_pin.viewer._style import CALIBRATED_COLOR, NOMINAL_COLOR

__all__ = [
    "CALIBRATED_COLOR",
    "NOMINAL_COLOR",
    "CalibratedSetup",
    "CalibrationScene",
    "LiveViewer",
    "SceneRobot",
    "calibration_scene",
    "show_calibration",
    "start_viewer",
    "static_html",
    "urdf_scene_robots",
    "write_static_html",
]
