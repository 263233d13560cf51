"""What ``calibrate`` writes: RESULT.json, the calibrated model and the HTML report.

``demo`` writes its RESULT.json with :func:`result_payload` too.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kalibrot_pin.cli._common import _Robot
from kalibrot_pin.files import OutputTransaction


def _result_payload(
    result: Any, robot: _Robot, args: argparse.Namespace, elapsed: float, data: Any = None
) -> dict[str, Any]:
    """RESULT.json of ``calibrate``; ``data``: what --data / --sockets / --dataset gave.

    With --test-fraction the nominal model is fitted on the training part, split off as
    :func:`kalibrot_pin.solvers.calibrate` split it (``args.seed``).
    """
    n_train = result.train_errors.n_samples
    fraction = getattr(args, "test_fraction", None)
    if data is not None and data.n_samples != n_train and isinstance(fraction, float):
        data = data.split(fraction, rng=args.seed)[0]
    if data is not None and data.n_samples != n_train:  # pragma: no cover - not the training set
        data = None
    return result_payload(
        result, robot, args.length_unit or "m", elapsed, angle_unit=args.angle_unit or "rad",
        data=data,
    )  # fmt: skip


def result_payload(
    result: Any,
    robot: _Robot,
    length_unit: str = "m",
    elapsed: float | None = None,
    *,
    angle_unit: str = "rad",
    data: Any = None,
) -> dict[str, Any]:
    """RESULT.json content of a command's robot (:func:`kalibrot_pin.results.result_record`).

    ``data``: the training data; RESULT.json's ``nominal`` entry is fitted on them.
    """
    from kalibrot_pin.results import result_record

    return result_record(
        result,
        robot=robot.describe(),
        chain=robot.chain,
        sensor_chain=robot.sensor_chain,
        length_unit=length_unit,
        angle_unit=angle_unit,
        elapsed=elapsed,
        data=data,
    )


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
    from kalibrot_pin.results import write_result

    write_result(path, payload, transaction=tx)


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
