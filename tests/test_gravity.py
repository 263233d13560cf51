"""Gravity torques of a chain's joints from an inertial model (for joint compliance)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kalibrot_pin.exceptions import URDFError
from kalibrot_pin.urdf import dh_from_urdf, load_robot_chain, load_robot_description
from kalibrot_pin.urdf.gravity import gravity_model

MUKCA = Path(__file__).resolve().parent / "data" / "mukca" / "panda.urdf"


def test_torques_equal_pinocchio_inverse_dynamics_at_rest():
    """An independent oracle: RNEA at zero velocity and acceleration is the gravity torque."""
    pin = pytest.importorskip("pinocchio")
    chain = load_robot_chain("panda", "panda_hand_tcp")
    g = gravity_model(chain)
    q = np.random.default_rng(0).uniform(-1.5, 1.5, (6, chain.n_joints))
    tau = g.torques(q)
    pm = pin.buildModelFromUrdf(str(load_robot_description("panda").urdf_path))
    data = pm.createData()
    for m in range(q.shape[0]):
        full = pin.neutral(pm)
        full[:7] = q[m]
        ref = pin.rnea(pm, data, full, np.zeros(pm.nv), np.zeros(pm.nv))
        np.testing.assert_allclose(tau[m], ref[:7], atol=1e-10)
    assert np.abs(tau[:, 1]).max() > 5.0  # the shoulder carries the arm (N m)
    # a payload of 2 kg at 0.1 m along the tip's z adds its own torque
    heavy = g.with_payload(2.0, (0.0, 0.0, 0.1), chain.tip_link).torques(q)
    assert np.abs(heavy - tau)[:, 1].max() > 1.0


def test_a_urdf_without_inertials_needs_another_source():
    chain = dh_from_urdf(MUKCA, "ball_link")
    with pytest.raises(URDFError, match="carry no mass .* give --inertias"):
        gravity_model(chain)
    g = gravity_model(chain, "panda")  # example-robot-data's Panda: same joints and axes
    assert g.source == "robot:panda" and g.origin_gap < 1e-9
    assert g.torques(np.zeros((1, 7))).shape == (1, 7)


def test_inertias_of_another_robot_are_refused():
    chain = dh_from_urdf(MUKCA, "ball_link")
    with pytest.raises(URDFError, match="has no joint 'panda_joint1'"):
        gravity_model(chain, "ur5")
    with pytest.raises(URDFError, match="neither a URDF file nor an example-robot-data robot"):
        gravity_model(chain, "no_such_robot")
