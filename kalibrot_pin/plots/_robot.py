"""The DH structure drawn in 3-D at one configuration (the paper's Figure 3b)."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from kalibrot_pin.exceptions import DatasetError
from kalibrot_pin.plots._figure import FloatArray


def plot_robot(
    model: Any,
    q: ArrayLike | None = None,
    *,
    ax: Any = None,
    color: str = "tab:orange",
    label: str | None = None,
    triad_scale: float | None = None,
    triads: bool = True,
) -> Any:
    """The DH structure in 3-D at one configuration (the paper's Figure 3b).

    Links are lines between the origins of DH frames 0..n and the tool; each frame gets
    a small x/y/z triad (red, green, blue). Call it twice on the same ``ax`` to compare
    two models.

    Args:
        model: A :class:`~kalibrot_pin.model.dh.DHModel`.
        q: Joint values, shape (n,) [rad, m] (default zeros).
        ax: A 3-D Axes (default: a new figure with one).
        color: Colour of the links.
        label: Legend label of the links (default ``model.name``).
        triad_scale: Triad length [m] (default 8 % of the robot's reach).
        triads: Draw the frame triads.

    Returns:
        The 3-D Axes. The link line (gid ``"links"``) holds the n + 2 origins.
    """
    from kalibrot_pin.model import as_configurations, forward_kinematics

    qq = np.zeros((1, model.n_joints)) if q is None else as_configurations(model, q)
    if qq.shape[0] != 1:
        raise DatasetError(f"`q` must be one configuration (n,), got shape {qq.shape}")
    fk = forward_kinematics(model, qq, frames=True)
    assert fk.frames is not None
    frames = np.concatenate([fk.frames[0], fk.transforms()[:1]], axis=0)  # (n + 2, 4, 4)
    origins = frames[:, :3, 3]
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.0, 6.0), layout="constrained")
        ax = fig.add_subplot(projection="3d")
    ax.plot(
        origins[:, 0], origins[:, 1], origins[:, 2], "-o", color=color, markersize=3,
        linewidth=2.0, label=label if label is not None else model.name, gid="links",
    )  # fmt: skip
    reach = float(np.max(np.linalg.norm(origins - origins[0], axis=1)))
    s = triad_scale if triad_scale is not None else max(0.08 * reach, 1e-3)
    if triads:
        for T in frames:
            for j, c in enumerate(("tab:red", "tab:green", "tab:blue")):
                end = T[:3, 3] + s * T[:3, j]
                ax.plot(*np.stack([T[:3, 3], end]).T, color=c, linewidth=1.0, gid="triad")
    _equal_3d(ax, origins)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    return ax


def _equal_3d(ax: Any, points: FloatArray) -> None:
    """Equal scale on the three axes, covering ``points`` (and what the axes already show)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    if ax.has_data() and getattr(ax, "_kalibrot_box", None) is not None:
        plo, phi = ax._kalibrot_box
        lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
    ax._kalibrot_box = (lo, hi)
    center = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)), 1e-3) * 1.1
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    with contextlib.suppress(AttributeError):  # matplotlib < 3.3
        ax.set_box_aspect((1.0, 1.0, 1.0))
