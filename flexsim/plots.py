"""Figures (matplotlib, Agg backend): drawn from finished arrays, never inside a physics loop.

Every function writes one PNG atomically and returns its path.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .atomic import atomic_path  # noqa: E402
from .fem import arm_shape  # noqa: E402

__all__ = ["plot_mode_shapes", "save_figure"]


def save_figure(fig, path):
    """Save ``fig`` to ``path`` atomically and close it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def plot_mode_shapes(model, path, count=4, scale_m=0.06):
    """Draw the first ``count`` flexible mode shapes of a :class:`~flexsim.fem.FemModel` on the arm.

    Each mode is scaled so that its largest point displacement is ``scale_m``, and drawn over the
    undeformed arm (grey).
    """
    spec = model.spec
    modes = model.modes
    count = min(count, modes.shapes.shape[1])
    q0 = np.zeros(model.ndof)
    q0[0], q0[model.ndof // 2] = model.theta_rad
    rigid = arm_shape(spec, q0, model.elements_per_link)
    cols = min(count, 2)
    rows = int(np.ceil(count / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.2 * rows), squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= count:
            ax.axis("off")
            continue
        phi = modes.shapes[:, k]
        # The linear displacement field of the mode (a mode may pair a large joint rotation with
        # an opposite deflection, which the nonlinear kinematics would exaggerate).
        h = 1e-7
        field = (arm_shape(spec, q0 + h * phi, model.elements_per_link)
                 - arm_shape(spec, q0 - h * phi, model.elements_per_link)) / (2 * h)
        amp = scale_m / max(np.abs(field).max(), 1e-12)
        for sign, style in ((1, "-"), (-1, "--")):
            shape = rigid + sign * amp * field
            for link, color in zip(shape, ("tab:blue", "tab:orange")):
                ax.plot(link[:, 0], link[:, 1], style, color=color, lw=2 if sign > 0 else 1)
        for link in rigid:
            ax.plot(link[:, 0], link[:, 1], color="0.7", lw=4, zorder=0)
        ax.plot(0, 0, "ks")
        ax.set_aspect("equal")
        ax.set_title(f"mode {k + 1}: {modes.frequencies_hz[k]:.2f} Hz")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    th = np.degrees(model.theta_rad)
    fig.suptitle(f"{spec.name}: flexible modes at θ = ({th[0]:.1f}°, {th[1]:.1f}°), "
                 f"{model.elements_per_link} elements per link")
    fig.tight_layout()
    return save_figure(fig, path)
