"""The blocks that several measurement models share: sensor frames and markers.

A sensor's frame is declared by every model measured in it, a marker by every model that
sees it (a tracker's points, a ball seated in sockets, a probe on a plane): the problem
keeps one block per name (:meth:`~kalibrot_pin.problem.measurements.MeasurementModel.declared_blocks`).
"""

from __future__ import annotations

from kalibrot_pin.problem.blocks import PointBlock, PoseBlock, RotationBlock
from kalibrot_pin.problem.state import FRAME_BLOCK, MARKER_ROTATION_BLOCK, frame_block, marker_block


def sensor_frame_block(sensor: str) -> PoseBlock:
    """The frame ``T_sensor_world`` of sensor ``sensor`` (``""``: the default sensor)."""
    return PoseBlock(
        name=frame_block(sensor),
        role="sensor",
        owner="measurement_frame" if not sensor else sensor,
        prefix=FRAME_BLOCK if not sensor else f"{FRAME_BLOCK}_{sensor}",
    )


def marker_point_block(k: int) -> PointBlock:
    """Marker ``k`` (1-based): its position in the tool frame."""
    name = marker_block(k)
    return PointBlock(name=name, role="marker", owner=name, prefix=name)


def marker_rotation_block() -> RotationBlock:
    """The tracked frame's rotation ``R_X`` in the tool frame (marker 1's orientation)."""
    return RotationBlock(
        name=MARKER_ROTATION_BLOCK, role="marker", owner="marker1", prefix="marker"
    )
