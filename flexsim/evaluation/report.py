"""What an evaluation leaves behind, drawn from its finished rows only: ``report.md`` (per
controller and family), box plots per controller, workspace heat maps (PNG), and which case is each
controller's worst (:func:`worst_case`; the runner re-runs it into a recording,
:func:`flexsim.evaluation.runner.record_worst_cases`). Nothing here runs physics.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path

import numpy as np

from flexsim.formatting import fmt
from flexsim.evaluation.suite import Suite

__all__ = ["report_markdown", "summary_rows", "plot_boxes", "box_values", "plot_workspace", "workspace_cell",
           "worst_case"]

#: Box-plot panels: row key, label, scale to the plotted unit.
_BOX_METRICS = (("settling_after_move_s", "settling time (s)", 1.0), ("final_error_rad", "final error (rad)", 1.0),
                ("residual_tip_m", "residual tip vibration (mm)", 1e3), ("peak_torque_nm", "peak torque (N·m)", 1.0))


def _not_run(row):
    """A case refused before its first step (its error says why: a move no plan fits in the
    budget, a loop too unstable to shape for): neither diverged nor unsettled."""
    return row.get("error") is not None and not row.get("diverged")


def summary_rows(rows):
    """Per controller (family None = all) and per (controller, family): the report's numbers."""
    keys = sorted({(r["controller"], r["family"]) for r in rows})
    out = []
    for ctrl, fam in [(c, None) for c in sorted({r["controller"] for r in rows})] + keys:
        sel = [r for r in rows if r["controller"] == ctrl and (fam is None or r["family"] == fam)]

        def vals(k):
            return [r[k] for r in sel if r.get(k) is not None]
        settle = vals("settling_after_move_s")
        out.append({"controller": ctrl, "family": fam, "success": sum(r["success"] for r in sel), "cases": len(sel),
                    "diverged": sum(bool(r.get("diverged", not r.get("stable", True))) for r in sel),
                    "settling_median_s": statistics.median(settle) if settle else None,
                    "settling_worst_s": (None if any(r.get("settling_after_move_s") is None for r in sel)
                                         else max(settle) if settle else None),
                    "unsettled": sum(r.get("settling_after_move_s") is None and not r.get("diverged")
                                     and not _not_run(r) for r in sel),
                    "not_run": sum(_not_run(r) for r in sel),
                    "final_error_worst_rad": max(vals("final_error_rad"), default=None),
                    "residual_tip_worst_m": max(vals("residual_tip_m"), default=None),
                    "tip_peak_worst_m": max(vals("tip_peak_m"), default=None),
                    "added_worst_s": max(vals("reference_added_s"), default=None),
                    "peak_torque_nm": max(vals("peak_torque_nm"), default=None),
                    "energy_median": statistics.median(vals("energy_n2m2s")) if vals("energy_n2m2s") else None})
    return out


def report_markdown(rows, suite: Suite, fast=None, files=(), sensor_torque=(), not_recorded=None,
                    not_written=None, friction_compensation=None) -> str:
    """Per controller and scenario family: success rate, settling (median, worst), final error,
    residual tip vibration, tip deflection during the move, the time reference shaping added, peak
    torque, control energy; ``fast``: the list of
    :func:`~flexsim.evaluation.runner.fast_path_error` results, if measured; ``sensor_torque``: the
    :func:`~flexsim.evaluation.sensor_torque.sensor_torques` of the controllers; ``not_recorded``:
    {controller: (case id, why)} for worst cases whose recording could not be made;
    ``not_written``: {figure file: why} for figures that could not be written;
    ``friction_compensation``: {controller: its starting friction estimate (N·m per joint)} for the
    controllers whose runs add Coulomb friction compensation at rest."""
    lines = [f"# Evaluation of suite {suite.name!r} ({len(suite.cases)} cases per controller)", ""]
    for e in fast or ():
        lines += [f"Fast path for {e['controller']} (MuJoCo `discrete`, {e['timestep_s']:g} s steps) against the "
                  f"accurate path on {', '.join(e['cases'])}: joint angles within {e['max_theta_diff_rad']:.2g} rad, "
                  f"tip deflection within {100 * e['max_tip_diff_rel']:.2g} % of its peak, settling times within "
                  f"{fmt(e['max_settling_diff_s'], '.2g')} s, same outcomes: {'yes' if e['agree'] else 'NO'}.", ""]
    if fast:
        lines += ["The fast path adds numerical damping ζ ≈ hω/2 to every mode: not for free vibration.", ""]
    lines += ["Diverged runs (MuJoCo reset, NaN, runaway tip or joint) are counted apart and feed no other column; "
              "a case \"not run\" was refused before its first step (its row's error says why).", "",
              "| controller | family | success | diverged | settling median (s) | settling worst (s) | final error worst "
              "(rad) | residual tip worst (mm) | tip during the move, worst (mm) | shaping added, worst (s) | "
              "peak torque (N·m) | energy median (N²·m²·s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary_rows(rows):
        parts = ([f"{s['unsettled']} not settled"] if s["unsettled"] else []) + (
            [f"{s['not_run']} not run"] if s["not_run"] else [])
        worst = ", ".join(parts) if parts else fmt(s["settling_worst_s"])
        tip = None if s["residual_tip_worst_m"] is None else 1e3 * s["residual_tip_worst_m"]
        lines.append(f"| {s['controller']} | {s['family'] or '**all**'} | {s['success']}/{s['cases']} | {s['diverged']} | "
                     f"{fmt(s['settling_median_s'])} | {worst} | {fmt(s['final_error_worst_rad'])} | {fmt(tip)} | "
                     f"{fmt(None if s['tip_peak_worst_m'] is None else 1e3 * s['tip_peak_worst_m'])} | "
                     f"{fmt(s['added_worst_s'])} | {fmt(s['peak_torque_nm'])} | {fmt(s['energy_median'])} |")
    if sensor_torque:
        st = sensor_torque[0]
        lines += ["", f"RMS torque the sensors cause (linear sampled loop at the arm's own configuration, "
                      f"{st['rate_hz']:g} Hz: encoder noise {st['noise_rad']:g} rad, the arm's encoder counts and "
                      f"gauge noise; Coulomb friction is MuJoCo's alone):", "",
                  "| controller | shoulder (N·m) | elbow (N·m) |", "|---|---|---|"]
        for s in sensor_torque:
            rms = s["rms_nm"] or (None, None)
            lines.append(f"| {s['controller']} | {fmt(rms[0], '.3g')} | {fmt(rms[1], '.3g')} |")
    if friction_compensation:
        lines += ["", "Coulomb friction compensation at rest (flexsim.sim.friction_compensation; in the MuJoCo runs only, the "
                      "linear twin has neither it nor the friction): " + "; ".join(
                          f"{name} from {1e3 * f[0]:.3g} / {1e3 * f[1]:.3g} mN·m"
                          for name, f in sorted(friction_compensation.items())) + "."]
    if files:
        lines += ["", "Files: " + ", ".join(f"[{Path(f).name}]({Path(f).as_posix()})" for f in files)]
    for name, (case_id, why) in sorted((not_recorded or {}).items()):
        lines += ["", f"Worst case of {name} ({case_id}) not recorded: {why}"]
    for name, why in sorted((not_written or {}).items()):
        lines += ["", f"{name} not written: {why}"]
    return "\n".join(lines) + "\n"


def box_values(rows, controller, key, scale=1.0):
    """The values of one box: ``key`` (× ``scale``) of every row of ``controller`` that has a
    finite one (a diverged or unsettled case has none)."""
    return [scale * r[key] for r in rows if r["controller"] == controller and r.get(key) is not None
            and math.isfinite(r[key])]


def plot_boxes(rows, path):
    """One panel per metric, one box per controller (successful and failed cases alike; cases
    that never settled are counted under the settling panel's title)."""
    from flexsim.io.plots import plt, save_figure

    ctrls = sorted({r["controller"] for r in rows})
    fig, axes = plt.subplots(1, len(_BOX_METRICS), figsize=(4.2 * len(_BOX_METRICS), 4.2), layout="constrained")
    for ax, (key, label, scale) in zip(axes, _BOX_METRICS):
        data = [box_values(rows, c, key, scale) for c in ctrls]
        ax.boxplot([d if d else [math.nan] for d in data], tick_labels=ctrls, showfliers=True)
        ax.set_yscale("log" if key != "settling_after_move_s" else "linear")
        ax.set_title(label, fontsize=10)
        ax.tick_params(axis="x", rotation=30, labelsize=8)
        if key == "settling_after_move_s":
            missing = [sum(1 for r in rows if r["controller"] == c and r.get(key) is None) for c in ctrls]
            ax.set_title(f"{label}\nnot settled: " + ", ".join(f"{c} {m}" for c, m in zip(ctrls, missing) if m)
                         if any(missing) else label, fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{len(rows)} cases: spread per controller (whiskers 1.5 IQR, points beyond)")
    save_figure(fig, path)


#: What a workspace heat map shows: row key, colour-bar label, scale to the shown unit, log colours,
#: and whether a stable run that failed still shows its value (a residual tip does; a settling time
#: does not exist then).
WORKSPACE_METRICS = {"settling": ("settling_after_move_s", "settling time after the move (s)", 1.0, False, False),
                     "tip": ("residual_tip_m", "residual tip vibration after the move (mm)", 1e3, True, True)}


def workspace_cell(row, metric="settling"):
    """What one case's cell of the workspace map shows: (the value in the shown unit, or None;
    the failure mark, or None). A successful case shows its value; a stable case that failed shows
    its residual tip (``metric="tip"``) but has no settling time; a failed case without a value is
    marked ✗ (diverged), "limit" (over the torque budget) or "unsettled"."""
    key, _, scale, _, every_stable = WORKSPACE_METRICS[metric]
    shown = row.get(key) is not None and bool(row["success"] or (every_stable and row.get("stable")))
    why = None
    if not row["success"] and not shown:
        why = "✗" if not row.get("stable") else "limit" if not row.get("within_limits", True) else "unsettled"
    return (scale * row[key] if shown else None), why


def plot_workspace(rows, suite: Suite, path, metric="settling"):
    """Heat map over the workspace: for each controller (a row of panels) and each workspace
    family, ``metric`` ("settling": the settling time; "tip": the residual tip vibration) per start
    θ2 (columns) and move size (rows); ✗ = diverged, pink = not settled or over the budget."""
    from matplotlib.colors import LogNorm

    from flexsim.io.plots import plt, save_figure

    key, label, scale, log, _ = WORKSPACE_METRICS[metric]

    done = {r["case_id"] for r in rows}
    present = {c.family for c in suite.cases if c.case_id in done}         # families with rows to show
    fams = [f for f, kind in suite.kinds.items() if kind == "workspace" and f in present]
    ctrls = sorted({r["controller"] for r in rows})
    if not fams or not ctrls:
        return False
    by = {(r["controller"], r["case_id"]): r for r in rows}
    fig, axes = plt.subplots(len(ctrls), len(fams), figsize=(6.5 * len(fams), 1.4 + 1.7 * len(ctrls)),
                             squeeze=False, layout="constrained")
    values = [scale * r[key] for r in rows if r.get(key) is not None and r[key] > 0]
    norm = (LogNorm(vmin=min(values + [1e-3]), vmax=max(values + [1e-2])) if log
            else plt.Normalize(vmin=0, vmax=max(values + [0.1])))
    image = None
    for j, fam in enumerate(fams):
        cases = [c for c in suite.cases if c.family == fam]
        th2 = sorted({round(math.degrees(c.start_rad[1])) for c in cases})
        sizes = []
        for c in cases:
            s = _size_label(c)
            if s not in sizes:
                sizes.append(s)
        for i, ctrl in enumerate(ctrls):
            ax = axes[i][j]
            grid = np.full((len(sizes), len(th2)), np.nan)
            failed = []
            for c in cases:
                r = by.get((ctrl, c.case_id))
                if r is None:
                    continue
                a, b = sizes.index(_size_label(c)), th2.index(round(math.degrees(c.start_rad[1])))
                value, why = workspace_cell(r, metric)
                if value is not None:
                    grid[a, b] = value
                if why is not None:
                    failed.append((a, b, why))
            image = ax.imshow(grid, aspect="auto", cmap="viridis", norm=norm,
                              extent=(-0.5, len(th2) - 0.5, len(sizes) - 0.5, -0.5))
            for a, b, why in failed:
                ax.add_patch(plt.Rectangle((b - 0.5, a - 0.5), 1, 1, color="#d62728" if why == "✗" else "#ff9896"))
                ax.text(b, a, why, ha="center", va="center", color="white" if why == "✗" else "black",
                        fontsize=10 if why == "✗" else 6)
            ax.set_xticks(range(len(th2)), [str(t) for t in th2], fontsize=7)
            ax.set_yticks(range(len(sizes)), sizes, fontsize=7)
            ax.set_title(f"{ctrl} — {fam}", fontsize=9)
            if i == len(ctrls) - 1:
                ax.set_xlabel("start θ2 (deg)")
    fig.colorbar(image, ax=axes, label=label, shrink=0.8)
    what = "settling time" if metric == "settling" else "residual tip vibration"
    fig.suptitle(f"Workspace: {what} of each move (θ1 from 0°; θ2 moves towards the straight arm);\n"
                 "red ✗ diverged, pink: not settled or over the torque limit", fontsize=10)
    save_figure(fig, path)
    return True


def _size_label(c):
    d1 = round(math.degrees(c.target_rad[0] - c.start_rad[0]))
    d2 = round(abs(math.degrees(c.target_rad[1] - c.start_rad[1])))
    return f"{c.profile} Δ({d1}°, {d2}°)"


def worst_case(rows, controller):
    """The controller's worst row that ran: unstable, then over limits, then unsettled (largest
    final error first), then the longest settling time. A case "not run" (refused before its first
    step) has nothing to record and is never the worst."""
    sel = [r for r in rows if r["controller"] == controller and not _not_run(r)]
    if not sel:
        return None

    def badness(r):
        fe = r.get("final_error_rad")
        fe = math.inf if fe is None or not math.isfinite(fe) else fe
        st = r.get("settling_after_move_s")
        return (not r.get("stable", False), not r.get("within_limits", True), not r.get("settled", False),
                fe if not r.get("settled", False) else (st if st is not None else 0.0))
    return max(sel, key=badness)
