"""The Kalibrot paper (IROS 2021): its joint-trajectory protocol and its simulated cases.

* :func:`paper_configurations`: 51 samples of a sinusoid per non-empty subset of moving
  joints;
* :data:`COMPONENTS`: the pose components of the paper, in its order;
* :class:`PaperCase`, :func:`paper_3r`, :func:`paper_stanford`, :func:`paper_kuka`: the
  paper's simulated test cases (true and initial DH tables, bounds, estimated parameters,
  components used);
* :func:`kalibrot_metric`: the cost the original package prints (``err``), in its own
  quaternion-sign-sensitive form or sign-aligned, to compare an estimate with its figures;
  :func:`kalibrot_quaternions`: its quaternion sign (branch) rule.

Re-exported by :mod:`kalibrot_pin.data.simulate`, which holds the generic simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError, ProblemError
from kalibrot_pin.geometry import quat_from_matrix
from kalibrot_pin.model import DHModel, as_configurations, forward_kinematics

__all__ = [
    "COMPONENTS",
    "PaperCase",
    "kalibrot_metric",
    "kalibrot_quaternions",
    "paper_3r",
    "paper_configurations",
    "paper_kuka",
    "paper_stanford",
]

FloatArray = NDArray[np.float64]
COMPONENTS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""The pose components of the paper, in its order (position, then quaternion scalar last)."""


def _vector(value: ArrayLike, name: str, n: int | None = None) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`{name}` must be numeric, got {value!r}") from err
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if n is not None else "(n,)"
        raise DatasetError(f"`{name}` must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DatasetError(f"`{name}` must be finite, got {arr.tolist()}")
    return arr


# --------------------------------------------------------------------------- configurations
def paper_configurations(q_min: ArrayLike, q_max: ArrayLike, points: int = 51) -> FloatArray:
    """Joint trajectories of the Kalibrot paper's simulated experiments.

    For each of the ``2^n - 1`` non-zero joint masks ``c`` (in the order of Matlab's
    ``combvec([1,0], ..., [1,0])``: the first joint toggles fastest, the first block has all
    joints moving, the all-zero mask is dropped), ``points`` samples ``k = 0 .. points-1`` of
    ``q = c * ((q_max - q_min) / 2 * sin(2 pi k / (points - 1)) + (q_max + q_min) / 2)``.
    Masked-out joints sit at 0.

    Args:
        q_min: Lower ends of the sinusoids, shape (n,) [rad or m].
        q_max: Upper ends, shape (n,).
        points: Samples per mask (the paper uses 51).

    Returns:
        Joint values, shape (points * (2^n - 1), n).

    Raises:
        DatasetError: Shapes differ, values are not finite, ``points < 2`` or n > 16.
    """
    lo = _vector(q_min, "q_min")
    hi = _vector(q_max, "q_max", lo.shape[0])
    n = lo.shape[0]
    if n < 1 or n > 16:
        raise DatasetError(f"`q_min` must have 1..16 joints (2^n - 1 masks), got {n}")
    if not isinstance(points, int | np.integer) or points < 2:
        raise DatasetError(f"`points` must be an integer >= 2, got {points!r}")
    k = np.arange(points, dtype=float)
    s = np.sin(2 * np.pi * (k / (points - 1)))  # this order reproduces the data bit for bit
    wave = (hi - lo) / 2 * s[:, None] + (hi + lo) / 2  # (points, n)
    j = np.arange(2**n - 1)
    masks = 1.0 - ((j[:, None] >> np.arange(n)) & 1)  # (2^n - 1, n), first joint fastest
    return (masks[:, None, :] * wave[None, :, :]).reshape(-1, n)


# --------------------------------------------------------------------------- paper cases
def _frozen(arr: ArrayLike, dtype: type = float) -> NDArray[Any]:
    out: NDArray[Any] = np.array(arr, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class PaperCase:
    """One simulated test case of the Kalibrot paper (IROS 2021) and its test scripts.

    Attributes:
        name: ``"3r"``, ``"stanford"`` or ``"kuka"``.
        true: The model the data were generated with.
        initial: The initial guess of the calibration.
        lower: Lower bounds of the DH parameters, shape (4 n,) (order of ``DHModel.vector``).
        upper: Upper bounds, shape (4 n,).
        estimate: Which DH parameters are estimated, shape (4 n,) bool.
        components: Pose components used in the cost, names from :data:`COMPONENTS`.
        q_min: Lower ends of the joint sinusoids, shape (n,) [rad or m].
        q_max: Upper ends, shape (n,).
        damping: Damping of the original solvers (the same for both).
        max_iter: Iteration cap of the original scripts.
    """

    name: str
    true: DHModel
    initial: DHModel
    lower: FloatArray
    upper: FloatArray
    estimate: NDArray[np.bool_]
    components: tuple[str, ...]
    q_min: FloatArray
    q_max: FloatArray
    damping: float
    max_iter: int = 1000

    def configurations(self) -> FloatArray:
        """The paper's joint trajectories for this case, shape (51 (2^n - 1), n)."""
        return paper_configurations(self.q_min, self.q_max)

    def __repr__(self) -> str:
        return (
            f"PaperCase({self.name!r}, {self.true.n_joints} joints, components {self.components})"
        )


def _case(
    name: str,
    types: str,
    true: list[list[float]],
    initial: list[list[float]],
    lower: list[list[float]],
    upper: list[list[float]],
    estimate: list[list[int]],
    components: tuple[str, ...],
    q_min: list[float],
    q_max: list[float],
    damping: float,
) -> PaperCase:
    return PaperCase(
        name=name,
        true=DHModel(np.array(true), tuple(types), name=f"paper_{name}"),
        initial=DHModel(np.array(initial), tuple(types), name=f"paper_{name}"),
        lower=_frozen(np.reshape(lower, -1)),
        upper=_frozen(np.reshape(upper, -1)),
        estimate=_frozen(np.reshape(estimate, -1), bool),
        components=components,
        q_min=_frozen(q_min),
        q_max=_frozen(q_max),
        damping=damping,
    )


def paper_3r() -> PaperCase:
    """The planar 3R arm of the paper (Table Ia): theta and a estimated, x, y, qz, qw used."""
    deg5 = math.radians(5.0)
    half, quarter = math.pi / 2, math.pi / 4
    return _case(
        "3r",
        "rrr",
        true=[[0, 0, 1, 0], [0, 0, 0.5, 0], [0, 0, 2, 0]],
        initial=[[0, 0, 0.9, 0], [0, 0, 0.4, 0], [0, 0, 1.9, 0]],
        lower=[[0, -deg5, a, -deg5] for a in (0.9, 0.4, 1.9)],
        upper=[[0.1, deg5, a, deg5] for a in (1.1, 0.6, 2.1)],
        estimate=[[0, 1, 1, 0]] * 3,
        components=("x", "y", "qz", "qw"),
        q_min=[-half, -quarter, -quarter],
        q_max=[half, quarter, quarter],
        damping=1.0,
    )


def paper_stanford() -> PaperCase:
    """The Stanford arm of the paper (Table Ib; joint 3 prismatic): all 24 parameters, 7 components."""
    pi, h = math.pi, math.pi / 2
    return _case(
        "stanford",
        "rrprrr",
        true=[
            [1, -h, 0, -h],
            [1.5, pi, 0, -h],
            [0, 0, 0, 0],
            [0.5, -h, 0, h],
            [0, -h, 0, -h],
            [0.1, 0, 0, 0],
        ],
        initial=[
            [0.9, -h, 0.1, -h],
            [1.35, pi, 0.05, -h],
            [0, 0, 0, 0],
            [0.3, -h, 0.05, h],
            [0, -h, 0.7, -h],
            [0.05, 0, 0, 0],
        ],
        lower=[
            [0.7, -h, 0, -h],
            [1.3, -pi, 0, -h],
            [-0.1, -h, -0.1, -h],
            [0.3, -h, 0, -h],
            [-0.1, -h, -0.1, -h],
            [0.05, -h, 0, -h],
        ],
        upper=[
            [1.2, h, 0.1, h],
            [1.7, pi, 0.5, h],
            [0.1, h, 0.1, h],
            [0.7, h, 0.1, h],
            [0.1, h, 1, h],
            [0.3, h, 0.1, h],
        ],
        estimate=[[1, 1, 1, 1]] * 6,
        components=COMPONENTS,
        q_min=[-pi, -pi / 4, 0, -pi, -h, -pi],
        q_max=[pi, pi / 4, 0.7, pi, h, pi],
        damping=1e-3,
    )


def paper_kuka() -> PaperCase:
    """The KUKA iiwa-like 7R arm of the Kalibrot tests: all 28 parameters, positions only.

    The true table uses the truncated constants 3.1415926 and 1.5707963 (the data were
    generated with them), and ``q_min[6] = +pi/2`` reproduces the original script's bug
    (joint 7 only takes the values 0 and pi/2).
    """
    pi, h = math.pi, math.pi / 2
    pt, ht = 3.1415926, 1.5707963
    d2, d5 = math.radians(2.0), math.radians(5.0)
    return _case(
        "kuka",
        "rrrrrrr",
        true=[
            [0.34, pt, 0, ht],
            [0, pt, 0, ht],
            [0.4, 0, 0, ht],
            [0, pt, 0, ht],
            [0.4, 0, 0, ht],
            [0, pt, 0, ht],
            [0.1257, 0, 0, 0],
        ],
        initial=[
            [0.2, pi - d2, 0.05, h],
            [0.05, pi, 0, h],
            [0.1, 0, 0, h],
            [0, pi, 0.1, h],
            [0.1, 0, 0, h],
            [0, pi - d2, 0, h],
            [0.3, 0, 0, 0],
        ],
        lower=[
            [0.2, pi - d5, 0, -h],
            [0, -pi, 0, -h],
            [0, 0, 0, -h],
            [0, -pi, 0, -h],
            [0, 0, 0, -h],
            [0, pi - d5, 0, -h],
            [0, 0, 0, 0],
        ],
        upper=[
            [0.4, pi, 0.1, h],
            [0.1, pi, 0, h],
            [0.5, 0, 0, h],
            [0, pi, 0.1, h],
            [0.5, 0, 0, h],
            [0, pi, 0, h],
            [0.3, 0, 0, 0],
        ],
        estimate=[[1, 1, 1, 1]] * 7,
        components=("x", "y", "z"),
        q_min=[-pi] + [-h] * 5 + [h],
        q_max=[pi] + [h] * 6,
        damping=1e-2,
    )


# --------------------------------------------------------------------------- Kalibrot's cost
_TRACE_TOL = 1e-12
"""Trace above which Kalibrot's quaternion conversion takes its ``qw`` branch."""


def kalibrot_quaternions(rotations: ArrayLike) -> FloatArray:
    """Quaternions (x, y, z, w) of rotations with the original Kalibrot's sign rule.

    A rotation has two quaternions, ``q`` and ``-q``. The original package's conversion picks
    one by the branch its formula takes, and that branch's pivot component is positive:

    * ``trace(R) > 1e-12``: the pivot is ``w``;
    * otherwise the largest diagonal entry decides: ``x`` when ``R_11 > R_22`` and
      ``R_11 > R_33``, else ``y`` when ``R_22 > R_33``, else ``z`` (so ``w`` may be negative).

    This package's own quaternions (:func:`kalibrot_pin.geometry.quat_from_matrix`) have
    ``w >= 0`` everywhere instead. Both rules give the same quaternion up to sign, and they
    can differ only for rotations by 120 degrees or more (``trace(R) <= 0``); there the
    original's sign jumps wherever the rotation crosses from one branch to another (at
    ``trace(R) = 1e-12`` or where two diagonal entries are equal).

    Args:
        rotations: Rotation matrices, shape (M, 3, 3) or (3, 3).

    Returns:
        Unit quaternions (x, y, z, w), shape (M, 4) (or (4,) for one rotation).

    Raises:
        DatasetError: ``rotations`` is not numeric, finite, of shape (..., 3, 3).
    """
    try:
        R = np.array(rotations, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`rotations` must be numeric, got {rotations!r}") from err
    if R.ndim not in (2, 3) or R.shape[-2:] != (3, 3):
        raise DatasetError(f"`rotations` must have shape (M, 3, 3) or (3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise DatasetError("`rotations` must be finite")
    q = quat_from_matrix(R)
    r11, r22, r33 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    pivot = np.where(
        r11 + r22 + r33 > _TRACE_TOL,
        3,
        np.where((r11 > r22) & (r11 > r33), 0, np.where(r22 > r33, 1, 2)),
    )
    sign = np.where(np.take_along_axis(q, pivot[..., None], axis=-1) < 0.0, -1.0, 1.0)
    return np.asarray(q * sign)


def _component_indices(dim: Sequence[int | str]) -> list[int]:
    """0-based indices into :data:`COMPONENTS` of names or Kalibrot's 1-based indices."""
    if isinstance(dim, str):
        dim = [dim]
    out: list[int] = []
    for d in dim:
        if isinstance(d, str):
            if d not in COMPONENTS:
                raise ProblemError(f"`dim`: unknown component {d!r}; expected one of {COMPONENTS}")
            k = COMPONENTS.index(d)
        elif isinstance(d, int | np.integer) and not isinstance(d, bool) and 1 <= d <= 7:
            k = int(d) - 1
        else:
            raise ProblemError(
                f"`dim`: {d!r} is neither a component name {COMPONENTS} nor a 1-based index "
                "1..7 (Kalibrot's `dim`)"
            )
        if k in out:
            raise ProblemError(f"`dim`: component {COMPONENTS[k]!r} is given twice")
        out.append(k)
    if not out:
        raise ProblemError("`dim` is empty; expected the used components, e.g. ('x', 'y', 'z')")
    return out


def kalibrot_metric(
    model: DHModel,
    Q: ArrayLike,
    P_m: ArrayLike,
    dim: Sequence[int | str] = COMPONENTS,
    W: ArrayLike | None = None,
    *,
    variant: Literal["kalibrot", "aligned"] = "kalibrot",
) -> float:
    """The cost the original Kalibrot prints (``err``) for a model on raw measured poses.

    With the model pose ``P_i = [p_i, q_i]`` (tool position [m], then the quaternion
    (x, y, z, w) of the tool rotation) at configuration ``i``, the measured pose ``Pm_i`` and
    the used components ``k`` in ``dim``::

        err = (1 / M) * sum_i sum_k (W_ik * (Pm_ik - P_ik))^2

    the mean over all M configurations of the squared weighted residual. It has no 1/2 (this
    package's ``result.cost`` is half the weighted sum), the weights multiply the residual
    (they enter squared) and the measured quaternion is used as it is in the file: not
    renormalised (:func:`kalibrot_pin.data.csv.read_kalibrot_pair` renormalises it) and not
    sign-aligned. The two variants differ only in the model quaternion's sign:

    * ``variant="kalibrot"``: the original's sign rule (:func:`kalibrot_quaternions`, the
      pivot of its conversion branch positive). This is the number Kalibrot prints and
      stores as its error per iteration. Where the model's rotation crosses a branch
      boundary near a half-turn, ``q`` changes to ``-q`` and the point's squared residual
      jumps by about ``|2 q|^2 = 4`` (with all four quaternion components used), so the
      cost jumps by about ``4 / M`` per such point, although the model hardly moved.
    * ``variant="aligned"``: the model quaternion's sign is chosen per point so that its
      dot product with the raw measured quaternion (all four components) is >= 0. It does
      not depend on any sign convention and is continuous in the model.

    Without quaternion components in ``dim`` both variants are the same number. Kalibrot's
    ``P(q, x)`` is standard DH with a base transform, which is what
    :func:`kalibrot_pin.model.forward_kinematics` computes for such a model (other
    conventions and a tool transform are accepted too: the formula only needs the pose).

    Args:
        model: The robot model (e.g. ``result.model``, or a :class:`PaperCase`'s ``true``).
        Q: Joint values, one configuration per row, shape (M, n) [rad or m] (Kalibrot's
            ``Q.T``).
        P_m: Measured poses ``[x y z qx qy qz qw]``, one per row, shape (M, 7) [m and unit-
            less] (Kalibrot's ``P_m.T``, all seven components, before its ``P_m(dim, :)``).
        dim: Used components: names from :data:`COMPONENTS` (``("x", "y", "qz", "qw")``) or
            Kalibrot's 1-based indices (``[1, 2, 6, 7]``); default all seven.
        W: Weights multiplying the residual of the used components: None (all 1), a
            scalar, shape (k,) per used component, or (M, k) per configuration (Kalibrot's
            ``W.T``), with k = ``len(dim)``.
        variant: ``"kalibrot"`` (the original's sign-sensitive number) or ``"aligned"``.

    Returns:
        The cost (unitless as printed; m^2 for position-only components at unit weights).

    Raises:
        DatasetError: ``Q`` or ``P_m`` have the wrong shape or non-finite values.
        ProblemError: Unknown ``variant``, bad ``dim`` or a ``W`` of the wrong shape.

    Example:
        The number Kalibrot printed for a 3R calibration, from its own files (the raw
        ``P_m``, not the renormalised one of ``read_kalibrot_pair``)::

            Q = np.loadtxt("Q_3r_3.csv", delimiter=",", skiprows=1)
            P_m = np.loadtxt("P_m_3r_3.csv", delimiter=",", skiprows=1)
            kalibrot_metric(result.model, Q, P_m, ("x", "y", "qz", "qw"))   # 0.0254700
            kalibrot_metric(result.model, Q, P_m, [1, 2, 6, 7], variant="aligned")
    """
    if variant not in ("kalibrot", "aligned"):
        raise ProblemError(f"`variant` must be 'kalibrot' or 'aligned', got {variant!r}")
    if not isinstance(model, DHModel):
        raise ProblemError(f"`model` must be a DHModel, got {type(model).__name__}")
    q = as_configurations(model, Q, "Q")
    M = q.shape[0]
    P = _measured_poses(P_m, M)
    idx = _component_indices(dim)
    fk = forward_kinematics(model, q)
    quat = kalibrot_quaternions(fk.rotations)
    if variant == "aligned":
        quat = np.where((np.sum(quat * P[:, 3:], axis=1) < 0.0)[:, None], -quat, quat)
    r = (P - np.concatenate([fk.positions, quat], axis=1))[:, idx]
    if W is not None:
        r = r * _residual_weights(W, M, len(idx))
    return float(np.sum(r * r) / M)


def _measured_poses(P_m: ArrayLike, M: int) -> FloatArray:
    """The measured poses (M, 7) ``[x y z qx qy qz qw]`` of :func:`kalibrot_metric`."""
    try:
        P = np.array(P_m, dtype=float)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"`P_m` must be numeric: {err}") from err
    if P.ndim == 1:
        P = P[None, :]
    if P.shape != (M, 7):
        hint = (
            " (one pose per row: transpose Kalibrot's 7 x m P_m)"
            if P.shape == (7, M)
            else " ([x y z qx qy qz qw] per row, one row per configuration of `Q`)"
        )
        raise DatasetError(f"`P_m` must have shape ({M}, 7), got {P.shape}{hint}")
    if not np.all(np.isfinite(P)):
        r, c = np.argwhere(~np.isfinite(P))[0]
        raise DatasetError(f"`P_m` row {r}, component {COMPONENTS[c]}: value is not finite")
    return P


def _residual_weights(W: ArrayLike, M: int, k: int) -> FloatArray:
    """The weights of :func:`kalibrot_metric`: a scalar, (k,) or (M, k), finite."""
    try:
        w = np.array(W, dtype=float)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"`W` must be numeric: {err}") from err
    if w.shape not in ((), (k,), (M, k)) or not np.all(np.isfinite(w)):
        raise ProblemError(
            f"`W` must be finite, a scalar or of shape ({k},) or ({M}, {k}) "
            f"for {k} used components, got shape {w.shape}"
        )
    return w
