"""Draw ``docs/img/dh_frames.png``: DH frames of one 3-joint arm in three conventions.

Standard DH ``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` (frame i on the axis of joint i+1),
modified DH ``Rx(alpha) Tx(a) Rz(theta) Tz(d)`` (frame i on the axis of joint i), and
modified DH with Hayati's ``beta`` (``Rx(alpha) Tx(a) Ry(beta) Rz(theta)``) on nearly
parallel axes. Frames come from :func:`kalibrot_pin.forward_kinematics` (``frames=True``);
x, y, z axes are red, green, blue; dashed lines are the joint axes.
Run: ``python docs/scripts/dh_figure.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from kalibrot_pin.model import DHModel, forward_kinematics

OUT = Path(__file__).resolve().parents[1] / "img" / "dh_frames"

CASES = [
    (
        "standard DH\nRz(θ) Tz(d) Tx(a) Rx(α)",
        DHModel([[0.3, 0.4, 0.0, np.pi / 2], [0.0, 0.6, 0.5, 0.0], [0.0, -0.5, 0.4, 0.0]], "rrr"),
    ),
    (
        "modified DH\nRx(α) Tx(a) Rz(θ) Tz(d)",
        DHModel(
            [[0.3, 0.4, 0.0, 0.0], [0.1, 0.6, 0.4, np.pi / 2], [0.0, -0.5, 0.5, 0.0]],
            "rrr",
            convention="modified",
        ),
    ),
    (
        "modified DH + Hayati β (link 3)\nRx(α) Tx(a) Ry(β) Rz(θ)",
        DHModel(
            [[0.3, 0.4, 0.0, 0.0], [0.1, 0.6, 0.4, np.pi / 2], [0.15, -0.5, 0.5, 0.0]],
            "rrr",
            convention="modified",
            hayati=(False, False, True),
        ),
    ),
]


def draw(ax, title: str, model: DHModel) -> None:
    """Draw the frames, links and joint axes of ``model`` at q = 0."""
    fk = forward_kinematics(model, np.zeros((1, model.n_joints)), frames=True)
    frames = fk.frames[0]
    origins = frames[:, :3, 3]
    ax.plot(*origins.T, color="0.3", linewidth=2.5)
    for i, T in enumerate(frames):
        for k, color in enumerate(("tab:red", "tab:green", "tab:blue")):
            end = T[:3, 3] + 0.18 * T[:3, k]
            ax.plot(*np.stack([T[:3, 3], end]).T, color=color, linewidth=1.8)
        ax.text(*(T[:3, 3] + 0.03), f"{{{i}}}", fontsize=9)
    # joint axes: z of the frame each joint turns about
    axis_frames = frames[:-1] if model.convention == "standard" else frames[1:]
    for T in axis_frames:
        z = T[:3, 2]
        seg = np.stack([T[:3, 3] - 0.3 * z, T[:3, 3] + 0.3 * z])
        ax.plot(*seg.T, color="0.5", linestyle="--", linewidth=1)
    ax.set_title(title, fontsize=10)
    centre = 0.5 * (origins.min(axis=0) + origins.max(axis=0))
    half = 0.5 * float(np.ptp(origins, axis=0).max()) + 0.25
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=22, azim=-60)


def main() -> None:
    """Write the figure as PNG and SVG."""
    fig = Figure(figsize=(13, 4.6), layout="constrained")
    for k, (title, model) in enumerate(CASES):
        draw(fig.add_subplot(1, 3, k + 1, projection="3d"), title, model)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "svg"):
        fig.savefig(f"{OUT}.{ext}", dpi=110, metadata={"Date": None} if ext == "svg" else None)
    print(f"wrote {OUT}.png and .svg")


if __name__ == "__main__":
    main()
