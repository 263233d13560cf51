import numpy as np
import pytest
from hypothesis import given, settings
from strategies import dh_models

from kalibrot_pin.exceptions import ConventionError, ModelError
from kalibrot_pin.model import DHModel, link_transform, split_link


def test_parameter_names_and_vector(stanford):
    assert stanford.parameter_names[:5] == ("d1", "theta1", "a1", "alpha1", "d2")
    assert len(stanford.parameter_names) == 24
    np.testing.assert_array_equal(stanford.vector, np.asarray(stanford.params).reshape(-1))
    hay = stanford.replace(hayati=(False, True, False, False, False, False))
    assert hay.parameter_names[4] == "beta2"


def test_model_is_immutable(stanford):
    with pytest.raises((AttributeError, TypeError)):
        stanford.params = np.zeros((6, 4))  # type: ignore[misc]
    with pytest.raises(ValueError):
        stanford.params[0, 0] = 3.0


@settings(max_examples=30, deadline=None)
@given(dh_models())
def test_with_vector_round_trip(model):
    x = model.vector + 0.1
    m2 = model.with_vector(x)
    np.testing.assert_array_equal(m2.vector, x)
    assert m2.joint_types == model.joint_types and m2.hayati == model.hayati
    assert model.with_vector(model.vector).allclose(model, atol=0)


@settings(max_examples=30, deadline=None)
@given(dh_models())
def test_split_link_recomposes(model):
    for i in range(model.n_joints):
        pre, kind, axis, post = split_link(model, i)
        q = 0.37
        J = np.eye(4)
        if kind == "R":
            c, s = np.cos(q), np.sin(q)
            a, b = (axis + 1) % 3, (axis + 2) % 3
            J[a, a], J[a, b], J[b, a], J[b, b] = c, -s, s, c
        else:
            J[axis, 3] = q
        np.testing.assert_allclose(pre @ J @ post, link_transform(model, i, q), atol=1e-13)


def test_standard_link_is_equation_1():
    d, th, a, al, q = 0.3, 0.4, 0.5, -0.6, 0.7
    m = DHModel([[d, th, a, al]], "r")
    t = th + q
    expected = np.array(
        [
            [np.cos(t), -np.sin(t) * np.cos(al), np.sin(t) * np.sin(al), a * np.cos(t)],
            [np.sin(t), np.cos(t) * np.cos(al), -np.cos(t) * np.sin(al), a * np.sin(t)],
            [0, np.sin(al), np.cos(al), d],
            [0, 0, 0, 1],
        ]
    )
    np.testing.assert_allclose(link_transform(m, 0, q), expected, atol=1e-15)
    mp = DHModel([[d, th, a, al]], "p")
    expected[:, :] = link_transform(DHModel([[d + q, th, a, al]], "r"), 0, 0.0)
    np.testing.assert_allclose(link_transform(mp, 0, q), expected, atol=1e-15)


def test_modified_link_is_craig():
    d, th, a, al, q = 0.3, 0.4, 0.5, -0.6, 0.7
    m = DHModel([[d, th, a, al]], "r", convention="modified")
    ct, st_, ca, sa = np.cos(th + q), np.sin(th + q), np.cos(al), np.sin(al)
    expected = np.array(
        [
            [ct, -st_, 0, a],
            [st_ * ca, ct * ca, -sa, -sa * d],
            [st_ * sa, ct * sa, ca, ca * d],
            [0, 0, 0, 1],
        ]
    )
    np.testing.assert_allclose(link_transform(m, 0, q), expected, atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"params": np.zeros((2, 3)), "joint_types": "rr"}, r"shape \(n, 4\)"),
        ({"params": np.zeros((2, 4)), "joint_types": "rrr"}, "3 entries but `params` has 2 rows"),
        ({"params": np.zeros((2, 4)), "joint_types": "rx"}, "joint 2: unknown joint type 'x'"),
        ({"params": [[0, np.nan, 0, 0], [0, 0, 0, 0]], "joint_types": "rr"}, "not finite: theta1"),
        ({"params": [[0, 0, 0, 0], [np.inf, 0, 0, 0]], "joint_types": "rr"}, "not finite: d2"),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "convention": "craig"},
            "unknown DH convention 'craig'",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rp", "hayati": (False, True)},
            "Hayati's variant needs a revolute",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "hayati": (True,)},
            "`hayati` has 1 entries",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "joint_names": ("a", "a")},
            "repeated: \\['a'\\]",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "base": np.eye(3)},
            r"`base` must have shape \(4, 4\)",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "tool": 2 * np.eye(4)},
            "`tool` last row",
        ),
        (
            {"params": np.zeros((2, 4)), "joint_types": "rr", "joint_limits": [[1, -1], [0, 1]]},
            "joint q1: lower limit",
        ),
        ({"params": "abc", "joint_types": "r"}, "`params` must be a numeric"),
    ],
)
def test_malformed_models_name_the_parameter(kwargs, match):
    with pytest.raises(ModelError, match=match):
        DHModel(**kwargs)


def test_convention_error_is_model_error():
    with pytest.raises(ConventionError):
        DHModel(np.zeros((1, 4)), "r", convention="dh")
