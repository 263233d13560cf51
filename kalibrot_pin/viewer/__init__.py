"""3-D view of a calibration in meshcat: nominal and calibrated robots, measured points.

A scene holds two robots under two root nodes, ``/meshcat/nominal`` (grey,
semi-transparent) and ``/meshcat/calibrated`` (solid orange), plus, under
``/meshcat/measurements``, the measured points (green), the points the calibrated model
predicts (purple), red error segments between them, estimated fixed points (blue) and
planes, and a triad for the measurement frame. With several configurations the robots step
through them as a meshcat animation (the "Animations" folder of the page's controls plays
it or scrubs through it).

A robot is a :class:`~kalibrot_pin.model.dh.DHModel`, drawn with simple geometry
(cylinders between the DH frame origins, one cylinder per revolute joint axis, a box
per prismatic joint), a :class:`SceneRobot` (a URDF's Pinocchio model and visual meshes,
with the chain's joints: :func:`urdf_scene_robots` builds the nominal and the calibrated
one), a :class:`DHTree` (several DH chains of one tree: a head and an arm, two arms on a
torso), or a ``(pinocchio.Model, pinocchio.GeometryModel)`` pair, e.g. from
``pinocchio.buildModelsFromUrdf(path, package_dirs=..., geometry_types=VISUAL)``;
any object with ``model`` and ``visual_model`` attributes (a ``RobotWrapper``) works too.
Meshes are sent as triangle soups (the BVH Pinocchio loaded), because meshcat
ignores the colour of a ``.dae`` file: that is how both robots get their own colour.

The scene is built in process, without a server: :meth:`CalibrationScene.html` writes a
self-contained page (three.js and the meshes inlined, works offline), and
:meth:`CalibrationScene.serve` starts a meshcat server and replays the scene into it. The
server's page listens on 127.0.0.1 only unless ``host`` says otherwise (meshcat's own
server listens on every interface), and the server exits with the process that started
it, even when that process is killed.

Frames: the robots' world frame (the URDF root, the DH world frame) is the scene frame.
:func:`calibration_scene` draws a calibration result on data in that frame: measured points
``inv(measurement_frame) · p_sensor`` with ``measurement_frame = T_sensor_root`` as in
``RESULT.json``, predictions ``FK_root_tip(q) · markers[k]``. :func:`show_calibration` takes
points in the **measurement frame** and its pose in the world frame, ``measurement_frame``
(``T_world_measurement``, identity by default, i.e. when the models' base transforms are
already expressed in the measurement frame).
"""

from __future__ import annotations

from kalibrot_pin.viewer._calibration import CalibratedSetup, calibration_scene
from kalibrot_pin.viewer._geometry import DHTree, SceneRobot, urdf_scene_robots
from kalibrot_pin.viewer._plan import PLAN_LABELS, plan_scene
from kalibrot_pin.viewer._scene import CalibrationScene, LiveViewer
from kalibrot_pin.viewer._show import show_calibration, start_viewer, static_html, write_static_html
from kalibrot_pin.viewer._style import CALIBRATED_COLOR, NOMINAL_COLOR

__all__ = [
    "CALIBRATED_COLOR",
    "NOMINAL_COLOR",
    "PLAN_LABELS",
    "CalibratedSetup",
    "CalibrationScene",
    "DHTree",
    "LiveViewer",
    "SceneRobot",
    "calibration_scene",
    "plan_scene",
    "show_calibration",
    "start_viewer",
    "static_html",
    "urdf_scene_robots",
    "write_static_html",
]
