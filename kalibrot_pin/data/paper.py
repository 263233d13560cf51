"""The Kalibrot paper (IROS 2021): its joint-trajectory protocol and its simulated cases.

* :func:`paper_configurations`: 51 samples of a sinusoid per non-empty subset of moving
  joints;
* :data:`COMPONENTS`: the pose components of the paper, in its order;
* :class:`PaperCase`, :func:`paper_3r`, :func:`paper_stanford`, :func:`paper_kuka`: the
  paper's simulated test cases (true and initial DH tables, bounds, estimated parameters,
  components used).

Re-exported by :mod:`kalibrot_pin.data.simulate`, which holds the generic simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.model import DHModel

__all__ = [
    "COMPONENTS",
    "PaperCase",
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
