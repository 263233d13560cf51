"""What ``calibrate`` writes: RESULT.json, the calibrated model and the HTML report.

``demo`` writes its RESULT.json with :func:`result_payload` too.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import _Robot
from kalibrot_pin.files import OutputTransaction


def _result_payload(
    result: Any, robot: _Robot, args: argparse.Namespace, elapsed: float
) -> dict[str, Any]:
    return result_payload(
        result, robot, args.length_unit or "m", elapsed, angle_unit=args.angle_unit or "rad"
    )


def result_payload(
    result: Any,
    robot: _Robot,
    length_unit: str = "m",
    elapsed: float | None = None,
    *,
    angle_unit: str = "rad",
) -> dict[str, Any]:
    """RESULT.json content: ``result.to_dict()`` with the robot, the units and named frames.

    With several sensors (``--sensor-per-file``), ``measurement_frames`` maps each sensor
    label to its frame and ``measurement_frame`` is the default sensor's.

    ``measurement_frame`` is ``result.measurement_frame`` unchanged: the pose of the DH
    model's world frame in the measurement frame, which for a URDF chain is the URDF ROOT
    link (so that ``p = measurement_frame * FK_root_tip(q) * markers[k]`` with the calibrated
    URDF in Pinocchio, joints off the chain at zero); ``measurement_frame_base_link`` is the
    pose of the chain's base link in the measurement frame.
    """
    import numpy as np

    from kalibrot_pin.geometry import xyz_quat_from_pose
    from kalibrot_pin.results import RESULT_FORMAT

    def pose(T: Any) -> dict[str, list[float]]:
        xyz, quat = xyz_quat_from_pose(np.asarray(T, dtype=float))
        return {"xyz": [float(v) for v in xyz], "quat_xyzw": [float(v) for v in quat]}

    payload = result.to_dict()
    payload["format"] = RESULT_FORMAT
    payload["robot"] = robot.describe()
    payload["units"] = {
        "length": "m",
        "angle": "rad",
        "input_length_unit": length_unit,
        "input_angle_unit": angle_unit,
    }
    if elapsed is not None:
        payload["wall_time"] = elapsed
    T_sensor_root = np.asarray(result.measurement_frame, dtype=float)
    frames = _sensor_frames(result)
    if frames:  # several sensors (--sensor-per-file): each one's frame, by label
        payload["measurement_frames"] = {s: pose(T) for s, T in frames.items()}
        default = result.problem.sensor.sensor
        T_sensor_root = frames[default]  # the default sensor's, also when every row is labelled
        payload["measurement_frame"] = pose(T_sensor_root)
    if robot.sensor_chain is not None:
        sc = robot.sensor_chain
        payload["root_link"] = robot.chain.root_link
        payload["sensor_link"] = sc.tip_link
        payload["measurement_frame_meaning"] = (
            f"pose of the sensor link {sc.tip_link!r} in the measurement frame (identity: the "
            "measurements are in its frame and the mount is in the calibrated URDF): "
            "p = measurement_frame * inv(FK_root_sensor(q)) * FK_root_tip(q) * markers[k]"
        )
    elif robot.chain is not None:
        chain = robot.chain
        payload["root_link"] = chain.root_link
        payload["measurement_frame_base_link"] = pose(T_sensor_root @ chain.base_link_pose)
        payload["measurement_frame_meaning"] = (
            f"pose of the URDF root link {chain.root_link!r} in the measurement frame: "
            "p = measurement_frame * FK_root_tip(q) * markers[k] (joints off the chain at 0); "
            "measurement_frame_base_link is the pose of the chain's base link "
            f"{chain.base_link!r}"
        )
    else:
        payload["measurement_frame_meaning"] = (
            "pose of the DH model's world frame in the measurement frame: "
            "p = measurement_frame * FK_tool(q) * markers[k]"
        )
    if frames:
        payload["measurement_frame_meaning"] += (
            f"; it is the frame of sensor {result.problem.sensor.sensor!r}, and "
            "measurement_frames holds every sensor's frame (the same meaning), by sensor label"
        )
    payload["markers_meaning"] = "pose of each marker in the tip frame, in the CSV marker order"
    return payload


def _sensor_frames(result: Any) -> dict[str, Any]:
    """``T_sensor_world`` of each sensor by label, when the rows name their sensors; else {}."""
    from kalibrot_pin.problem import frame_block

    labels = [m.sensor for m in result.problem.sensors]
    if not any(labels):
        return {}
    return {s: result.state.values[frame_block(s)] for s in labels}


def _plan_outputs(
    tx: OutputTransaction, args: argparse.Namespace, robot: _Robot, inputs: Sequence[Path]
) -> None:
    """Plan and reserve --out, --result and --report in ``tx``, before any work."""
    tx.add_inputs([*inputs, robot.chain.urdf_path if robot.chain is not None else None])
    tx.add_file(args.out, label="--out")
    tx.add_file(args.result, label="--result")
    tx.add_directory(args.report, label="--report")
    tx.reserve()


def _write_model_output(robot: _Robot, result: Any, out: Path, tx: OutputTransaction) -> None:
    """Write the calibrated model: a patched URDF, or a DH JSON / generated URDF."""
    markers = [] if robot.branches else list(result.markers)
    if robot.chain is not None:
        from kalibrot_pin.urdf import write_calibrated_urdf

        write_calibrated_urdf(
            robot.chain,
            result.model,
            out,
            measurement_frame=None,
            markers=markers,
            others=_other_chains(robot, result),
            transaction=tx,
        )
        return
    if out.suffix.lower() == ".json":
        from kalibrot_pin.data.model_file import write_dh_model

        spec = robot.spec
        write_dh_model(
            out,
            result.model,
            lower=None if spec is None else spec.lower,
            upper=None if spec is None else spec.upper,
            estimate=None if spec is None else spec.estimate,
            transaction=tx,
        )
        return
    from kalibrot_pin.urdf import urdf_from_dh

    tx.write_text(out, urdf_from_dh(result.model))


def _other_chains(robot: _Robot, result: Any) -> list[tuple[Any, ...]]:
    """The sensor chain (--sensor) or the branches (--tip A,B), calibrated, to patch too.

    A branch carries its marker (marker column k on branch k).
    """
    markers = list(result.markers)
    out: list[tuple[Any, ...]] = []
    for chain, name in _other_names(robot):
        item: tuple[Any, ...] = (chain, result.state.chain_model(name))
        if robot.branches:
            k = list(robot.branches).index(name)
            item += (markers[k : k + 1],)
        out.append(item)
    return out


def _other_names(robot: _Robot) -> list[tuple[Any, str]]:
    """The other chains of :func:`_other_chains` with their names in the problem."""
    from kalibrot_pin.model import SENSOR_CHAIN

    out: list[tuple[Any, str]] = []
    if robot.sensor_chain is not None:
        out.append((robot.sensor_chain, SENSOR_CHAIN))
    out.extend((chain, tip) for tip, chain in (robot.branches or {}).items())
    return out


def _write_json(path: Path, payload: dict[str, Any], tx: OutputTransaction) -> None:
    tx.write_text(path, json.dumps(payload, indent=1, allow_nan=False) + "\n")


def _write_report(
    directory: Path,
    result: Any,
    data: Any,
    test: Any,
    robot: _Robot,
    tx: OutputTransaction,
    *,
    kfold: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> None:
    from kalibrot_pin.report import write_report

    nominal_scene = calibrated_scene = None
    if robot.chain is not None:
        if progress is not None:
            progress("loading the meshes")
        nominal_scene, calibrated_scene = _urdf_scenes(robot, result)
    write_report(
        directory,
        result,
        data,
        test if not isinstance(test, float) else None,
        chain=robot.chain,
        others=_other_names(robot),
        kfold=kfold,
        nominal_scene=nominal_scene,
        calibrated_scene=calibrated_scene,
        progress=progress,
        transaction=tx,
    )


def _urdf_scenes(robot: _Robot, result: Any) -> tuple[Any, Any]:
    """(pinocchio model, visual geometry) of the nominal and the calibrated URDF."""
    from kalibrot_pin.viewer import urdf_scene_robots

    return urdf_scene_robots(robot.chain, result.model, others=_other_chains(robot, result))
