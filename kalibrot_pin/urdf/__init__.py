"""URDF in and out: the URDF tree, the chain as an exact DH model, the calibrated URDF.

* :func:`parse_urdf` reads and checks the XML into a :class:`URDFTree`;
* :func:`dh_from_urdf` fits DH (or Hayati) frames to the chain's joint axes and returns a
  :class:`URDFChain`: the :class:`~kalibrot_pin.model.DHModel` plus the constant offsets
  from each DH frame to its URDF link frame, so that export is exact;
  :func:`dh_chains_from_urdf` gives the two chains of a sensor on the robot (tip and sensor
  branches from their common ancestor), :func:`dh_tree_from_urdf` a trunk and its branches
  (two hands on a torso);
* :func:`write_calibrated_urdf` patches only the chain's joint ``<origin>`` elements in the
  original text (meshes, ``<mimic>``, ``<transmission>`` and comments kept verbatim);
  :func:`urdf_from_dh` generates a URDF from a bare DH model;
* :func:`urdf_origin_changes` / :func:`calibration_origin_changes` list what a calibration
  changed, joint origin by joint origin, in the URDF's own frames (with 1-sigma std from a
  covariance);
* :func:`load_robot_chain` gives the robots of example-robot-data by name.
"""

from __future__ import annotations

from kalibrot_pin.urdf.chain import (
    URDFChain,
    common_ancestor,
    dh_chains_from_urdf,
    dh_from_urdf,
    dh_tree_from_urdf,
)
from kalibrot_pin.urdf.diff import (
    OriginChange,
    calibration_origin_changes,
    format_origin_changes,
    urdf_origin_changes,
)
from kalibrot_pin.urdf.export import (
    MARKER_LINK_PREFIX,
    MEASUREMENT_FRAME_LINK,
    calibrated_link_poses,
    calibrated_urdf_text,
    nearest_rpy,
    write_calibrated_urdf,
)
from kalibrot_pin.urdf.fit import DEFAULT_PARALLEL_TOLERANCE, dh_frames, joint_frames
from kalibrot_pin.urdf.generate import urdf_from_dh
from kalibrot_pin.urdf.gravity import (
    AXIS_TOLERANCE,
    GRAVITY,
    GravityModel,
    gravity_from_record,
    gravity_model,
)
from kalibrot_pin.urdf.robots import (
    RobotDescription,
    available_robots,
    load_robot_chain,
    load_robot_description,
    robots_directory,
)
from kalibrot_pin.urdf.tree import KNOWN_TYPES, MOVING_TYPES, URDFJoint, URDFTree, parse_urdf

__all__ = [
    "AXIS_TOLERANCE",
    "DEFAULT_PARALLEL_TOLERANCE",
    "GRAVITY",
    "GravityModel",
    "KNOWN_TYPES",
    "MARKER_LINK_PREFIX",
    "MEASUREMENT_FRAME_LINK",
    "MOVING_TYPES",
    "OriginChange",
    "RobotDescription",
    "URDFChain",
    "URDFJoint",
    "URDFTree",
    "available_robots",
    "calibrated_link_poses",
    "calibration_origin_changes",
    "calibrated_urdf_text",
    "common_ancestor",
    "dh_chains_from_urdf",
    "dh_frames",
    "dh_from_urdf",
    "dh_tree_from_urdf",
    "format_origin_changes",
    "gravity_from_record",
    "gravity_model",
    "joint_frames",
    "load_robot_chain",
    "load_robot_description",
    "nearest_rpy",
    "parse_urdf",
    "robots_directory",
    "urdf_from_dh",
    "urdf_origin_changes",
    "write_calibrated_urdf",
]
