"""A measurement type defined outside the package, registered and used through the public API.

The contract (issue 21): a new kind of measurement is one module with a subclass of
``MeasurementModel`` and a registry entry, here ``register_measurement_type`` from a test
module, with no edit to the package. The type is real: a touch probe on the robot's tool
seated on a reference sphere of known radius (the calibration balls of a cell), the rows
labelled ``sphere...`` in the ``point`` column. Its centre is unknown (a block it brings,
named as a fixed point's, so that the package's known distances apply between the
centres), its radius known (a measurement option, ``--sphere-radius`` on the command line).
It fixes neither the base pose nor the scale (a robot shrunk to a point puts every contact
on a sphere of any radius): the distances between the centres do.

What the package must do with it, untouched: build problems from data (its ``from_data``),
check its data (its ``validate``), solve (its rows and exact Jacobian), hold what it cannot
determine (its ``fixes``), report its figures (its ``metrics``), offer its option on the
command line, and write it to RESULT.json.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pytest

from kalibrot_pin.cli import main
from kalibrot_pin.data import MeasurementSet, perturb_model, random_configurations, reach_points
from kalibrot_pin.data.csv import write_measurements
from kalibrot_pin.exceptions import InsufficientData, ProblemError
from kalibrot_pin.model import chain_pass, forward_kinematics
from kalibrot_pin.problem import (
    BASE_BLOCK,
    DH_BLOCK,
    MEASUREMENT_TYPES,
    TOOL_BLOCK,
    CalibrationProblem,
    Evaluation,
    MeasurementModel,
    ModelContext,
    ModelOption,
    PointBlock,
    ProblemOptions,
    marker_block,
    measurement_options,
    point_block,
    predicted_points,
    register_measurement_type,
    rigid_parameters,
    unregister_measurement_type,
)
from kalibrot_pin.solvers import calibrate
from kalibrot_pin.urdf import load_robot_chain

RADIUS = 0.0125  # a 25 mm calibration ball [m]
NOISE = 2e-5  # probing noise along the normal [m]
PROBE = np.array([0.04, -0.02, 0.12])  # the probe's tip centre in the tool frame [m]
CENTRES = {
    "sphereA": np.array([0.45, -0.20, 0.15]),
    "sphereB": np.array([0.35, 0.30, 0.35]),
    "sphereC": np.array([-0.30, 0.35, 0.25]),
}


def _parse_radius(text: str, units: Any) -> float:
    value = float(text) * units.length
    if not value > 0:
        raise ProblemError(f"--sphere-radius: expected a positive length, got {text!r}")
    return value


@dataclass(frozen=True)
class SphereContact(MeasurementModel):
    """A probe tip seated on a sphere of known radius and unknown centre (one row each)::

    r = R - |p(q) - c|        (p: the tip centre, c: the sphere's centre, world frame)
    """

    label: str = ""
    radius: float = RADIUS

    kind: ClassVar[str] = "test_sphere"
    priority: ClassVar[int] = 55  # before the free sockets: it claims its labels
    options: ClassVar[tuple[ModelOption, ...]] = (
        ModelOption(
            name="sphere_radius",
            flag="--sphere-radius",
            metavar="R",
            help="the radius of the reference spheres (rows labelled sphere... in the point "
            "column), in the length unit",
            parse=_parse_radius,
        ),
    )
    metric_pooling: ClassVar[Mapping[str, str]] = {"sphere_error": "rms"}
    metric_labels: ClassVar[Mapping[str, str]] = {"sphere_error": "sphere contact error"}

    @property
    def centre(self) -> str:
        return point_block(self.label)  # a point: the package's distances apply to it

    @property
    def blocks(self) -> tuple[str, ...]:
        return (DH_BLOCK, BASE_BLOCK, TOOL_BLOCK, marker_block(1), self.centre)

    @property
    def row_components(self) -> tuple[str, ...]:
        return ("sphere",)

    @property
    def row_groups(self) -> tuple[str, ...]:
        return ("sphere",)

    @property
    def row_units(self) -> tuple[str, ...]:
        return ("m",)

    @classmethod
    def from_data(cls, data: MeasurementSet, context: ModelContext) -> tuple[MeasurementModel, ...]:
        radius = context.option("sphere_radius")
        labels = data.label("point")
        if radius is None or labels is None:
            return ()
        found = dict.fromkeys(str(x) for x in labels if str(x).startswith("sphere"))
        return tuple(cls(name=f"{cls.kind}:{x}", label=x, radius=float(radius)) for x in found)

    def claims(self) -> frozenset[tuple[str, str]]:
        return frozenset({("point", self.label)})

    def declared_blocks(self) -> tuple[Any, ...]:
        name = marker_block(1)
        return (PointBlock(name=name, role="marker", owner=name, prefix=name),)

    def new_blocks(self) -> tuple[Any, ...]:
        return (
            PointBlock(name=self.centre, role="nuisance", owner=self.label,
                       prefix=f"sphere_{self.label}"),
        )  # fmt: skip

    def initial_values(self) -> dict[str, Any]:
        return {self.centre: np.zeros(3)}

    def sample_rows(self, obs: Any) -> np.ndarray:
        labels = obs.labels.get("point")
        if labels is None:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(labels == self.label).astype(np.int64)

    def start(self, state: Any, obs: Any, rows: np.ndarray) -> dict[str, Any]:
        pts = predicted_points(state, obs.q[rows])  # the marker not known yet: any radius
        A = np.c_[2.0 * pts, np.ones(len(pts))]
        return {self.centre: np.linalg.lstsq(A, np.sum(pts**2, axis=1), rcond=None)[0][:3]}

    def validate(self, state: Any, obs: Any, rows: np.ndarray | None) -> None:
        if rows is not None and np.unique(np.round(obs.q[rows], 6), axis=0).shape[0] < 4:
            raise InsufficientData(
                f"sphere {self.label!r}: fewer than 4 distinct contacts; a sphere's centre needs 4"
            )

    def fixes(self, estimated: Callable[[str], bool]) -> frozenset[str]:
        return frozenset()

    def evaluate(self, state: Any, obs: Any, idx: Any, jacobian: bool) -> Evaluation:
        q = obs.q[idx]
        cp = chain_pass(state.model, q, jacobian=jacobian, points=state.markers[:1])
        c = np.asarray(state.values[self.centre], dtype=float)
        d = cp.points[0] - c[:, None]  # (3, Mc)
        dist = np.linalg.norm(d, axis=0)
        res = (self.radius - dist)[None, :]
        if not jacobian:
            return Evaluation(res)
        u = d / dist  # d|p - c| / dp
        Jp = np.einsum("im,cim->cm", u, cp.jacobian_points[:, :3])[:, None, :]
        n4 = state.model.n_params
        marker = np.einsum("im,iam->am", u, cp.rotation)[:, None, :]
        return Evaluation(
            res,
            {
                DH_BLOCK: Jp[:n4],
                BASE_BLOCK: Jp[n4 : n4 + 6],
                TOOL_BLOCK: Jp[n4 + 6 : n4 + 12],
                marker_block(1): marker,
                self.centre: -u[:, None, :],
            },
        )

    def metrics(self, state: Any, obs: Any, rows: Any) -> dict[str, float]:
        if rows is None or rows.size < 4:
            return {}
        pts = predicted_points(state, obs.q[rows])
        c = _fit_centre(pts, self.radius)
        return {
            "sphere_error": float(
                np.sqrt(np.mean((np.linalg.norm(pts - c, axis=1) - self.radius) ** 2))
            )
        }


def _fit_centre(points: np.ndarray, radius: float) -> np.ndarray:
    """The centre (3,) of a sphere of ``radius`` through ``points`` (M, 3).

    The algebraic fit (any radius: |p|^2 = 2 c . p + k, linear), then Gauss-Newton with the
    radius known.
    """
    A = np.c_[2.0 * points, np.ones(len(points))]
    c = np.linalg.lstsq(A, np.sum(points**2, axis=1), rcond=None)[0][:3]
    for _ in range(50):
        d = points - c
        n = np.linalg.norm(d, axis=1)
        J = -d / n[:, None]
        step = np.linalg.lstsq(J, n - radius, rcond=None)[0]
        c = c - step
        if np.abs(step).max() < 1e-14:
            break
    return c


@pytest.fixture(scope="module", autouse=True)
def registered():
    register_measurement_type(SphereContact)
    yield
    unregister_measurement_type(SphereContact.kind)


def _contacts(true, seed, per_sphere=25):
    """Probe contacts on the three spheres by the true robot (noise along the normal)."""
    rng = np.random.default_rng(seed)
    qs, labels = [], []
    for label, c in CENTRES.items():
        n = rng.normal(size=(4 * per_sphere, 3))
        n[:, 2] = np.abs(n[:, 2]) + 0.3  # the upper part of the ball
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        targets = c + (RADIUS + rng.normal(0.0, NOISE, (n.shape[0], 1))) * n
        q0 = random_configurations(true, n.shape[0], rng)
        q, ok = reach_points(true, q0, targets, marker=PROBE)
        q = q[ok][:per_sphere]
        assert q.shape[0] == per_sphere, label
        qs.append(q)
        labels += [label] * per_sphere
    q = np.vstack(qs)
    return MeasurementSet(
        q, true.joint_names, np.zeros((q.shape[0], 0, 3)), labels={"point": tuple(labels)}
    )


@pytest.fixture(scope="module")
def sphere_cell():
    nominal = load_robot_chain("ur5").model
    true = perturb_model(nominal, rng=21)
    return nominal, true, _contacts(true, 1), _contacts(true, 2)


DISTANCES = [
    (a, b, float(np.linalg.norm(CENTRES[a] - CENTRES[b])))
    for i, a in enumerate(CENTRES)
    for b in list(CENTRES)[i + 1 :]
]
OPTIONS = ProblemOptions(measurements={"sphere_radius": RADIUS, "distance": DISTANCES})


def test_the_registry_and_the_command_line_know_the_new_type():
    assert MEASUREMENT_TYPES["test_sphere"] is SphereContact
    assert "sphere_radius" in {o.name for o in measurement_options()}
    with pytest.raises(ProblemError, match="already registered"):

        @dataclass(frozen=True)
        class Other(SphereContact):  # another class of the same kind
            pass

        register_measurement_type(Other)
    with pytest.raises(ProblemError, match="one of the package's own types"):
        unregister_measurement_type("fixed_point")


def test_problems_are_built_from_its_models_and_its_jacobian_is_exact(sphere_cell):
    nominal, _, train, _ = sphere_cell
    problem = CalibrationProblem.for_data(nominal, train, OPTIONS)
    assert sorted(m.kind for m in problem.measurements) == ["distance"] * 3 + ["test_sphere"] * 3
    # the distances fix the scale, nothing the base pose: the set-up holds the rigid ones
    assert set(problem.gauge) == set(rigid_parameters(nominal))
    alone = CalibrationProblem.for_data(
        nominal, train, ProblemOptions(measurements={"sphere_radius": RADIUS})
    )
    assert "no known distance" in " ".join(alone.gauge.values())  # nothing fixes the scale
    assert "test sphere measurements do not fix the robot's base pose" in problem.gauge["d1"]
    obs = problem.observations(train)
    state = problem.initial_state(obs).retract(
        np.random.default_rng(0).normal(0, 0.01, problem.layout.size)
    )
    N, h = problem.layout.size, 1e-6
    for m in problem.measurements:
        J = problem.jacobian(state, obs, model=m.name)
        for j in range(N):
            d = np.zeros(N)
            d[j] = h
            fd = (
                problem.residuals_by_model(state.retract(-d), obs)[m.name]
                - problem.residuals_by_model(state.retract(d), obs)[m.name]
            ) / (2 * h)
            np.testing.assert_allclose(
                J[:, :, j], fd, atol=1e-7, err_msg=problem.parameter_names[j]
            )


def test_too_few_contacts_are_refused_by_the_type(sphere_cell):
    nominal, _, train, _ = sphere_cell
    few = train.subset(np.r_[0:3, 25:75])  # three contacts on sphereA
    with pytest.raises(InsufficientData, match="sphere 'sphereA': fewer than 4 distinct"):
        calibrate(nominal, few, problem=OPTIONS)


def test_it_calibrates_to_the_probing_noise(sphere_cell):
    nominal, true, train, test = sphere_cell
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate(nominal, train, problem=OPTIONS, test=test)
        before = calibrate(nominal, train, problem=OPTIONS, test=test, options=_no_iterations())
    assert res.success, res.message
    held_out = res.test_errors.metrics["sphere_error"]
    # the true robot's own contacts are off their spheres by the probing noise
    fk = forward_kinematics(true, test.q)
    tip = fk.positions + np.einsum("mij,j->mi", fk.rotations, PROBE)
    centres = np.array([CENTRES[x] for x in test.label("point")])
    floor = float(np.sqrt(np.mean((np.linalg.norm(tip - centres, axis=1) - RADIUS) ** 2)))
    assert floor == pytest.approx(NOISE, rel=0.3)
    assert held_out < 2.0 * floor, (held_out, floor)
    assert before.test_errors.metrics["sphere_error"] > 5 * held_out
    assert f"sphere contact error {held_out * 1e3:.4g} mm" in res.summary()  # its own words


def _no_iterations():
    from kalibrot_pin.solvers import SolverOptions

    return SolverOptions(max_iter=0)


def test_the_command_line_takes_its_option_and_records_it(sphere_cell, tmp_path):
    nominal, _, train, test = sphere_cell
    write_measurements(tmp_path / "train.csv", train)
    write_measurements(tmp_path / "test.csv", test)
    out = tmp_path / "r.json"
    argv = [
        "calibrate", "--robot", "ur5", "--data", tmp_path / "train.csv", "--test",
        tmp_path / "test.csv", "--result", out, "--sphere-radius", "12.5", "--length-unit", "mm",
        *(f"--distance={a}:{b}={d * 1e3:.9f}" for a, b, d in DISTANCES),
    ]  # fmt: skip
    assert main([str(a) for a in argv]) == 0
    payload = json.loads(out.read_text(encoding="utf-8"))
    kinds = [m["kind"] for m in payload["measurements"]]
    assert kinds == ["test_sphere"] * 3 + ["distance"] * 3
    assert payload["measurements"][0]["radius"] == pytest.approx(RADIUS)
    assert payload["test"]["metrics"]["sphere_error"] < 5 * NOISE
    assert set(payload["gauge"]) == {"d1", "theta1"}
    bad = [str(a) for a in argv] + ["--sphere-radius", "-1", "--force"]
    assert main(bad) == 2
