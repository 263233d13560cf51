"""Shared by the tests: hypothesis strategies (random DH robots, configurations) and robots."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from kalibrot_pin.geometry import exp3, exp6, transform
from kalibrot_pin.model import DHModel


@st.composite
def poses(draw, scale: float = 1.0) -> np.ndarray:
    """A random rigid transform (4, 4)."""
    w = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)))
    t = np.array(draw(st.lists(st.floats(-scale, scale), min_size=3, max_size=3)))
    return transform(exp3(w), t)


@st.composite
def dh_models(draw, min_joints: int = 1, max_joints: int = 7) -> DHModel:
    """A random DH robot: random joint types, convention, Hayati links, base and tool."""
    n = draw(st.integers(min_joints, max_joints))
    types = draw(st.lists(st.sampled_from("rp"), min_size=n, max_size=n))
    convention = draw(st.sampled_from(["standard", "modified"]))
    hayati = [t == "r" and draw(st.booleans()) for t in types]
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    params = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    return DHModel(
        params=params,
        joint_types="".join(types),
        convention=convention,
        hayati=tuple(hayati),
        base=draw(poses()),
        tool=draw(poses(0.2)),
    )


def configurations(model: DHModel, m: int, seed: int) -> np.ndarray:
    """m random joint configurations (rad / m) of ``model``."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (m, model.n_joints))
    pris = model.is_prismatic
    q[:, pris] = rng.uniform(-0.3, 0.3, (m, int(pris.sum())))
    return q


def ur5_like(joint_names: tuple[str, ...] = ()) -> DHModel:
    """A UR5-like standard DH arm (parallel axes 2-3-4), the shared small test robot."""
    p2 = np.pi / 2
    params = [
        [0.089, 0, 0, p2],
        [0, 0, -0.425, 0],
        [0, 0, -0.392, 0],
        [0.109, 0, 0, p2],
        [0.095, 0, 0, -p2],
        [0.082, 0, 0, 0],
    ]
    return DHModel(params, "rrrrrr", joint_names=joint_names)


def arm6(name: str | None = None) -> DHModel:
    """A 6R arm (standard DH) of the solver tests: UR-like offsets, a spherical-ish wrist."""
    return DHModel(
        [
            [0.35, 0.0, 0.05, np.pi / 2],
            [0.0, np.pi / 2, 0.45, 0.0],
            [0.0, 0.0, 0.05, np.pi / 2],
            [0.40, 0.0, 0.0, -np.pi / 2],
            [0.0, 0.0, 0.0, np.pi / 2],
            [0.08, 0.0, 0.0, 0.0],
        ],
        "rrrrrr",
        name=name,
    )


SENSOR_FRAME = exp6(np.array([1.2, -0.4, 0.3, 0.2, -0.1, 0.7]))
"""A tracker pose ``T_sensor_world`` far from the identity."""
MARKER_POSE = exp6(np.array([0.03, -0.02, 0.06, 0.1, 0.2, -0.3]))
"""A marker pose in the tool frame, off the last axis."""


def sensor_problem(model: DHModel, n_markers: int = 1, orientation: str = "log", options=None):
    """A problem of one sensor measuring ``n_markers`` points (and an orientation)."""
    from kalibrot_pin.problem import CalibrationProblem, SensorMeasurement

    sensor = SensorMeasurement(name="sensor", n_markers=n_markers, orientation=orientation)
    return CalibrationProblem.build(model, [sensor], options)
