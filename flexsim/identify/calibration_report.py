"""The report of a calibration (:mod:`flexsim.identify.calibration`): a Markdown page (the parameter table with
its intervals, the fit per channel, the delay's profile, the log's modes where the excitation is a
multisine) and one figure (each channel measured, predicted at the nominal and the fitted values,
and the residual), written atomically after the fit — never inside it."""

from __future__ import annotations

from pathlib import Path

from flexsim.errors import SpecError

__all__ = ["write_report"]

_UNITS = {"theta1": "rad", "theta2": "rad", "strain_root1": "1", "strain_root2": "1", "accel_tip1": "m/s²",
          "accel_tip2": "m/s²"}


def write_report(cal, out_dir, log, excitation_nm):
    """``out_dir/report.md`` and ``out_dir/fit.png`` of calibration ``cal`` on ``log``."""
    from flexsim.atomic import atomic_path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _figure(cal, log, out / "fit.png")
    lines = ["# Calibration", "",
             f"Closed-loop output error on MuJoCo (`mujoco.sysid`'s Levenberg–Marquardt), {cal.iterations} "
             f"iterations, {cal.provenance['evaluations']} runs, {cal.time_s:.0f} s; the first "
             f"{cal.provenance['window_s']:g} s of the log searched, all {len(log) * log.sample_period_s:g} s "
             f"for the intervals. "
             f"Channels: {', '.join(cal.provenance['channels'])}. Intervals: 95 %, widened by the residual's "
             f"correlation.", "",
             "| parameter | nominal | fitted | ± 95 % | unit | change |", "|---|---|---|---|---|---|"]
    for n in cal.names:
        nom, val = cal.nominal[n], cal.values[n]
        change = f"{(val / nom - 1) * 100:+.2f} %" if nom else "—"
        lines.append(f"| {n} | {nom:.6g} | {val:.6g} | {cal.intervals[n]:.3g} | {cal.units[n]} | {change} |")
    lines += ["", "| channel | NRMSE at the nominal values | fitted |", "|---|---|---|"]
    for c in cal.nrmse_after:
        lines.append(f"| {c} ({_UNITS.get(c, '')}) | {cal.nrmse_before[c]:.4f} | {cal.nrmse_after[c]:.4f} |")
    if cal.nrmse_unseen:
        lines += ["", "Over the log after the search's window (the part it did not see): NRMSE " +
                  ", ".join(f"{c} {v:.4f}" for c, v in cal.nrmse_unseen.items()) + "."]
    if cal.delay_costs:
        lines += ["", "The sensor delay, profiled (cost at the fitted values): " +
                  ", ".join(f"{d} samples: {c:.4g}" for d, c in sorted(cal.delay_costs.items())) + "."]
    modes = _modes(log, excitation_nm)
    if modes:
        lines += ["", "Modes of the log's frequency response (non-parametric: the indirect closed-loop FRF, "
                      "`flexsim.identify.identification`), torque of joint 1 to strain_root1:", "",
                  "| mode | frequency (Hz) | damping ratio |", "|---|---|---|"]
        lines += [f"| {i + 1} | {f:.3f} | {z:.4f} |" for i, (f, z) in enumerate(modes)]
    lines += ["", "![fit](fit.png)", ""]
    with atomic_path(out / "report.md") as tmp:
        Path(tmp).write_text("\n".join(lines), encoding="utf-8")


def _modes(log, excitation_nm):
    """Frequencies and damping of the log's first two modes, where its excitation is a multisine."""
    if "strain_root1" not in log.columns:
        return []
    try:
        from flexsim.identify.identification import closed_loop_frf, modal_peaks

        frf = closed_loop_frf(log, excitation_nm)
        return list(modal_peaks(frf, output=0, joint=0, count=2, min_hz=5.0))
    except SpecError:            # not a multisine, or too short for a period: the report says nothing of modes
        return []


def _figure(cal, log, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexsim.atomic import atomic_path

    chans = list(cal.measured)
    t = log.time_s
    fig, axes = plt.subplots(len(chans), 2, figsize=(13, 2.4 * len(chans)), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1]})
    zoom = t <= t[0] + min(2.0, t[-1] - t[0])
    for i, c in enumerate(chans):
        a, b = axes[i]
        m = cal.measured[c]
        a.plot(t[zoom], m[zoom], color="k", lw=1.2, label="log")
        if c in cal.prediction_before:
            a.plot(t[zoom], cal.prediction_before[c][zoom], color="tab:orange", lw=0.9, ls="--",
                   label=f"nominal (NRMSE {cal.nrmse_before[c]:.3f})")
        if c in cal.prediction:
            a.plot(t[zoom], cal.prediction[c][zoom], color="tab:blue", lw=0.9,
                   label=f"fitted (NRMSE {cal.nrmse_after[c]:.3f})")
            b.plot(t, cal.prediction[c] - m, color="tab:blue", lw=0.5)
        a.set_ylabel(f"{c} ({_UNITS.get(c, '')})")
        a.legend(fontsize=7, loc="upper right")
        b.set_title("residual, fitted (whole log)" if i == 0 else "", fontsize=8)
    axes[-1][0].set_xlabel("time (s)")
    axes[-1][1].set_xlabel("time (s)")
    fig.suptitle("flexsim identify: the log against the MuJoCo arm at the nominal and the fitted parameters")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
