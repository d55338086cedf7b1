"""Figures (matplotlib, Agg backend): drawn from finished arrays, never inside a physics loop.

Every function writes one PNG atomically and returns its path.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexsim.atomic import atomic_path  # noqa: E402
from flexsim.model.fem import arm_shape  # noqa: E402

__all__ = ["plot_mode_shapes", "save_figure", "plot_robustness", "plot_sensitivities",
           "plot_robust_tradeoff"]


def save_figure(fig, path):
    """Save ``fig`` to ``path`` atomically and close it; figures are PNG, and a path that says
    otherwise is refused before anything is written."""
    from pathlib import Path

    from flexsim.errors import SpecError

    if Path(path).suffix.lower() != ".png":
        plt.close(fig)
        raise SpecError(f"figure {str(path)!r}: figures are written as PNG; name the file *.png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def plot_mode_shapes(model, path, count=4, scale_m=0.06):
    """Draw the first ``count`` flexible mode shapes of a :class:`~flexsim.model.fem.FemModel` on the arm.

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


def plot_comparison(modes, response, path, sweep=None):
    """FEM against MuJoCo: traces of θ1, θ2, v_tip for one pulse, mode errors, and (optionally)
    the amplitude sweep's NRMSE."""
    ncols = 3 if sweep else 2
    fig = plt.figure(figsize=(6 * ncols, 8))
    grid = fig.add_gridspec(3, ncols)
    t = response.time_s
    nr = response.nrmse
    rows = [("θ1 − θ1(0) (deg)", np.degrees(response.theta_fem[:, 0] - response.theta_fem[0, 0]),
             np.degrees(response.theta_mujoco[:, 0] - response.theta_fem[0, 0]), nr["theta1"]),
            ("θ2 − θ2(0) (deg)", np.degrees(response.theta_fem[:, 1] - response.theta_fem[0, 1]),
             np.degrees(response.theta_mujoco[:, 1] - response.theta_fem[0, 1]), nr["theta2"]),
            ("v_tip (mm)", 1e3 * response.v_tip_fem, 1e3 * response.v_tip_mujoco, nr["v_tip"])]
    for i, (label, fem, mj, err) in enumerate(rows):
        ax = fig.add_subplot(grid[i, 0])
        ax.plot(t, fem, color="tab:orange", lw=2, label="FEM (linear)")
        ax.plot(t, mj, color="tab:blue", lw=1, ls="--", label="MuJoCo (nonlinear)")
        ax.set_ylabel(label)
        ax.set_title(f"NRMSE {100 * err:.2f} %", fontsize=9, loc="right")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
            ax.set_title(f"pulse response, {response.amplitude_deg:g}° per joint", loc="left", fontsize=10)
    ax.set_xlabel("time (s)")
    ax = fig.add_subplot(grid[:, 1])
    k = np.arange(1, len(modes.fem_hz) + 1)
    ax.bar(k, 100 * modes.rel_err, color="tab:blue")
    for ki, f, e in zip(k, modes.fem_hz, modes.rel_err):
        ax.annotate(f"{f:.1f} Hz", (ki, 100 * e), textcoords="offset points",
                    xytext=(0, -12 if e < 0 else 4), ha="center", fontsize=8)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("flexible mode")
    ax.set_ylabel("MuJoCo − FEM (% of FEM)")
    ax.set_title("natural frequencies")
    ax.grid(alpha=0.3)
    if sweep:
        ax = fig.add_subplot(grid[:, 2])
        amp = [r.joint_excursion_deg.max() for r in sweep]
        for key, color in (("theta1", "tab:green"), ("theta2", "tab:red"), ("v_tip", "tab:purple")):
            ax.loglog(amp, [100 * r.nrmse[key] for r in sweep], "o-", color=color, label=key)
        ax.axhline(5, color="0.5", ls=":", lw=1)
        ax.set_xlabel("largest joint motion of the nonlinear arm (deg)")
        ax.set_ylabel("NRMSE of the linear prediction (%)")
        ax.set_title("where the linear model stops predicting")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_step_responses(t, responses, path, title):
    """The paper's Fig. 5–8 layout: one column per stepped joint, rows θ1, θ2, v_tip.

    ``responses`` maps a label to y of shape (2, K, ≥3) from
    :func:`flexsim.linear.linear_loop.step_responses` (or the MuJoCo equivalent).
    """
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    rows = [("θ1 (rad)", 0, 1.0), ("θ2 (rad)", 1, 1.0), ("v_tip (mm)", 2, 1e3)]
    colors = {}
    for label, y in responses.items():
        # "X linear" / "X MuJoCo" pairs share a colour: solid for linear, dashed for MuJoCo.
        base = label.rsplit(" ", 1)[0] if label.endswith((" linear", " MuJoCo")) else label
        color = colors.setdefault(base, f"C{len(colors) % 10}")
        style = "--" if label.endswith(" MuJoCo") else "-"
        for j in range(2):
            for i, (name, col, scale) in enumerate(rows):
                axes[i, j].plot(t, scale * y[j][:, col], style, color=color, label=label, lw=1.4)
    for j in range(2):
        axes[0, j].set_title(f"unit step on r{j + 1}")
        axes[-1, j].set_xlabel("time (s)")
        for i, (name, _, _) in enumerate(rows):
            axes[i, j].set_ylabel(name)
            axes[i, j].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_pareto(rows, path, nu0=None):
    """γ and ν against n for the mixed designs (the paper's trade-off)."""
    ok = [r for r in rows if r.get("gamma") is not None]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    n = [r["n"] for r in ok]
    ax1.semilogx(n, [r["gamma"] for r in ok], "o-", label="γ (design plant)")
    ax1.semilogx(n, [r["gamma_full_order"] for r in ok], "s--", label="γ (full FEM)")
    ax1.semilogx(n, [r["nu"] for r in ok], "o-", label="ν = ‖T2‖₂ (design plant)")
    if nu0:
        ax1.semilogx(n, [k * nu0 for k in n], ":", color="0.5", label="bound n·ν0")
    ax1.set_xlabel("n")
    ax1.set_yscale("log")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    ax1.set_title("mixed H2/H∞: norms against n")
    ax2.plot([r["nu"] for r in ok], [r["gamma"] for r in ok], "o-")
    for r in ok:
        ax2.annotate(f"n={r['n']:g}", (r["nu"], r["gamma"]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax2.set_xlabel("ν = ‖T2‖₂")
    ax2.set_ylabel("γ = ‖[W1S; W2KS; W3T]‖∞")
    ax2.set_title("Pareto front")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_robust_tradeoff(points, nu0, path, title="robust γ/ν trade-off"):
    """The paper's Fig. 7 for the robust designs: worst-case γ and ν against n, and γ against ν,
    each point labelled with how many grid points its loops hold (``points``: dicts of
    :class:`flexsim.design.robust_sweep.TradeoffPoint`)."""
    ok = [p for p in points if p.get("gamma") is not None and p.get("n") is not None]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    n = [p["n"] for p in ok]
    ax1.plot(n, [p["gamma"] for p in ok], "o-", label="γ: worst-case ‖w → z∞‖∞")
    ax1.plot(n, [p["nu"] for p in ok], "s-", label="ν: worst-case ‖w → z2‖₂")
    ax1.plot(n, [k * nu0 for k in n], ":", color="0.5", label="bound n·ν0")
    if n and max(n) / min(n) > 10:
        ax1.set_xscale("log")
    ax1.set_xlabel("n")
    ax1.set_yscale("log")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    ax1.set_title("worst case over the model set, against n", fontsize=10)
    ax2.plot([p["nu"] for p in points if p.get("nu")], [p["gamma"] for p in points if p.get("nu")], "o-")
    same = {}                      # designs that came out the same point share one label
    for p in points:
        if p.get("nu") is not None:
            same.setdefault((round(p["nu"], 9), round(p["gamma"], 9)), []).append(p)
    for (nu, gamma), ps in same.items():
        held = "/".join(str(c["stable"]) for c in ps[0]["grid"])
        names = ["H2 design" if p["n"] is None else f"n={p['n']:g}" for p in ps]
        ax2.annotate(f"{', '.join(names)} ({held} stable)", (nu, gamma), textcoords="offset points",
                     xytext=(4, 4), fontsize=7)
    ax2.set_xlabel("ν (worst case)")
    ax2.set_ylabel("γ (worst case)")
    ax2.set_title("Pareto front; in brackets: grid points stable per loop condition", fontsize=10)
    ax2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _grid_cells(pts, value):
    """Cells θ2 × payload of grid points: the worst (min) of ``value(point)`` over E, and a mask of
    cells where some E is unstable."""
    th2 = sorted({p["theta2_rad"] for p in pts})
    pay = sorted({p["payload_kg"] for p in pts})
    cell = np.full((len(pay), len(th2)), np.nan)
    bad = np.zeros((len(pay), len(th2)), bool)
    for p in pts:
        i, j = pay.index(p["payload_kg"]), th2.index(p["theta2_rad"])
        if not p["stable"]:
            bad[i, j] = True
            continue
        v = value(p)
        cell[i, j] = v if np.isnan(cell[i, j]) else min(cell[i, j], v)
    return th2, pay, cell, bad


def _heat_panel(ax, fig, pts, value, text, label, vmax, title):
    th2, pay, cell, bad = _grid_cells(pts, value)
    _, _, txt, _ = _grid_cells(pts, text)
    top = max(vmax, np.nanmax(cell) if np.any(np.isfinite(cell)) else vmax)
    im = ax.imshow(np.where(bad, np.nan, cell), origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=top)
    for i in range(len(pay)):
        for j in range(len(th2)):
            if bad[i, j]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="#d62728", alpha=0.85,
                                           hatch="xx", edgecolor="white"))
                ax.text(j, i, "unstable", ha="center", va="center", fontsize=6, color="white")
            else:
                ax.text(j, i, f"{txt[i, j]:.2g}", ha="center", va="center", fontsize=7,
                        color="white" if cell[i, j] < 0.55 * top else "black")
    ax.set_xticks(range(len(th2)), [f"{np.degrees(t):.0f}" for t in th2])
    ax.set_yticks(range(len(pay)), [f"{m:g}" for m in pay])
    ax.set_xlabel("θ2 (deg)")
    ax.set_ylabel("payload (kg)")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label=label)


def plot_robustness(report_dict, path, title="robustness"):
    """Heat maps over θ2 × payload of a :func:`flexsim.linear.loop_analysis.robustness_grid` report
    (as ``to_dict()``): per cell, the worst over the E factors of min(ζ near modes 1, 2), red
    hatching where any E is unstable, and the slowest pole's real part written in the cell. One
    panel per analysis (continuous, sampled), and with margins one more: the delay margin (ms,
    colour) and the disk gain margin (dB, text) of the sampled loop, worst over E."""
    panels = [(k, report_dict[k]) for k in ("continuous", "sampled") if report_dict.get(k)]
    sampled = report_dict.get("sampled") or {}
    with_margins = bool(sampled.get("points")) and "margins" in sampled["points"][0]
    n = len(panels) + with_margins
    fig, axes = plt.subplots(1, n, figsize=(6.2 * n, 3.6), squeeze=False)
    for ax, (key, summ) in zip(axes[0], panels):
        rate = f" at {summ['rate_hz']:g} Hz" if key == "sampled" else ""
        _heat_panel(ax, fig, summ["points"], lambda p: min(x for x in p["zeta_flex"][:2] if x is not None),
                    lambda p: -p["max_pole_real"], "ζ", 0.15,
                    f"{key}{rate}: {summ['stable']}/{summ['total']} stable\n"
                    f"colour: min ζ(modes 1,2) over E; text: slowest decay rate (1/s)")
    if with_margins:
        delay = f", {sampled['delay_samples']}-sample delay" if sampled.get("delay_samples") else ""
        _heat_panel(axes[0][-1], fig, sampled["points"],
                    lambda p: 1e3 * min(p["margins"]["delay_margin_s"] or np.inf, 1.0),
                    lambda p: p["margins"]["disk_gain_margin_db"] or np.inf, "delay margin (ms)", 2.0,
                    f"sampled at {sampled['rate_hz']:g} Hz{delay}: margins at the torque inputs\n"
                    f"colour: delay margin (ms); text: disk gain margin (dB), worst over E")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_sensitivities(freq_hz, curves, path, title="sensitivities"):
    """Singular values (largest and smallest) of S, T and KS against frequency, one panel each.

    Parameters
    ----------
    freq_hz : array_like
    curves : dict
        ``"S"``, ``"T"``, ``"KS"``: frequency responses, shape (len(freq_hz), 2, 2); S, T in
        rad/rad, KS in N·m/rad.
    """
    units = {"S": "r → e (rad/rad)", "T": "r → θ (rad/rad)", "KS": "r → τ (N·m/rad)"}
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8), squeeze=False)
    for ax, key in zip(axes[0], ("S", "T", "KS")):
        sv = np.linalg.svd(curves[key], compute_uv=False)
        ax.loglog(freq_hz, sv[:, 0], color="#1f77b4", label="σ̄ (largest)")
        ax.loglog(freq_hz, sv[:, -1], color="#ff7f0e", label="σ̲ (smallest)")
        ax.set_title(f"{key}: {units[key]}", fontsize=9)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("singular value")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].axhline(2.0, color="grey", ls=":", lw=1)      # ‖S‖∞ = 2: the usual 6 dB line
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
