"""Every metric held to a curve whose answer is known in closed form: first- and second-order step
responses (10–90 % rise time, 2 % settling time, overshoot, steady-state error), a sinusoidal tip
(peak and RMS after the move), a constant torque (peak and energy), and the evaluation's own
settling band after the move."""

import math

import numpy as np
import pytest
import scipy.optimize

from flexsim.evaluation.rows import SETTLE_TOL_RAD, _settle_time
from flexsim.sim.metrics import joint_metrics, manoeuvre_metrics, tip_metrics, torque_metrics

DT = 1e-5


def test_first_order_step():
    tau = 0.2
    t = np.arange(0, 3.0, DT)
    y = 0.5 + 1.5 * (1 - np.exp(-t / tau))                   # from 0.5 to 2.0 rad
    m = joint_metrics(t, y, 0.5, 2.0)
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9), abs=2 * DT)
    assert m["settling_time_2pct_s"] == pytest.approx(tau * math.log(50), abs=2 * DT)
    assert m["overshoot_pct"] == 0.0
    tail = t[int(0.95 * len(t)):]
    assert m["steady_state_error_rad"] == pytest.approx(1.5 * np.mean(np.exp(-tail / tau)), rel=1e-6)
    assert m["final_rad"] == pytest.approx(y[-1])


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
def test_second_order_step(zeta):
    wn = 8.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.atan2(math.sqrt(1 - zeta ** 2), zeta)

    def y(t):
        return 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta ** 2)
    t = np.arange(0, 12.0, DT)
    m = joint_metrics(t, y(t), 0.0, 1.0)
    assert m["overshoot_pct"] == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-6)
    t10 = scipy.optimize.brentq(lambda s: y(s) - 0.1, 0, math.pi / wd)
    t90 = scipy.optimize.brentq(lambda s: y(s) - 0.9, 0, math.pi / wd)
    assert m["rise_time_s"] == pytest.approx(t90 - t10, abs=2 * DT)
    # 2 % settling: the last time |y − 1| = 0.02, found on the analytic curve by root finding
    # between its extrema (t_k = kπ/ωd), from the last extremum outside the band
    k = max(k for k in range(1, 200) if abs(y(k * math.pi / wd) - 1) > 0.02)
    ts = scipy.optimize.brentq(lambda s: abs(y(s) - 1) - 0.02, k * math.pi / wd, (k + 1) * math.pi / wd)
    assert m["settling_time_2pct_s"] == pytest.approx(ts, abs=2 * DT)


def test_never_settled_and_no_move():
    t = np.arange(0, 1.0, 1e-3)
    m = joint_metrics(t, 1 - np.exp(-t), 0.0, 1.0)            # still 37 % off at the end
    assert m["settling_time_2pct_s"] is None
    still = joint_metrics(t, 0.3 + 0.01 * np.sin(t), 0.3, 0.3)
    assert still["rise_time_s"] is None and still["peak_deviation_rad"] == pytest.approx(0.01 * np.sin(1.0 - 1e-3),
                                                                                             rel=1e-3)


def test_tip_after_the_move():
    t = np.arange(0, 2.0, 1e-4)
    a, w = 3e-4, 2 * math.pi * 20
    v = np.where(t > 1.0, a * np.sin(w * t), 5 * a * np.sin(w * t))   # 5× during the move
    m = tip_metrics(t, v, 1.0)
    assert m["peak_m"] == pytest.approx(5 * a, rel=1e-4)
    assert m["residual_peak_m"] == pytest.approx(a, rel=1e-4)
    assert m["residual_rms_m"] == pytest.approx(a / math.sqrt(2), rel=1e-3)
    assert tip_metrics(t, v, 5.0)["residual_peak_m"] is None


def test_torque_peak_and_energy():
    t = np.arange(0, 2.0, 1e-3)
    tau = np.column_stack([np.full_like(t, 0.3), np.where(t < 1.0, -0.2, 0.0)])
    m = torque_metrics(t, tau)
    assert m["peak_nm"] == pytest.approx([0.3, 0.2])
    assert m["energy_n2m2s"] == pytest.approx(0.3 ** 2 * 2.0 + 0.2 ** 2 * 1.0, rel=1e-9)


def test_manoeuvre_metrics_keeps_the_joints_apart():
    t = np.arange(0, 2.0, 1e-3)
    theta = np.column_stack([1 - np.exp(-t / 0.1), 0.5 * (1 - np.exp(-t / 0.3))])
    m = manoeuvre_metrics(t, theta, np.zeros_like(t), np.zeros((t.size, 2)), (0.0, 0.0), (1.0, 0.5), 0.5)
    assert m["theta1"]["settling_time_2pct_s"] == pytest.approx(0.1 * math.log(50), abs=2e-3)
    assert m["theta2"]["settling_time_2pct_s"] == pytest.approx(0.3 * math.log(50), abs=2e-3)


def test_evaluation_settling_is_the_band_after_the_move():
    """The suite's settling time: from the end of the move until the error stays within
    SETTLE_TOL_RAD (0.01°), on every joint."""
    t = np.arange(0, 3.0, 1e-3)
    end = 1.0
    err = np.column_stack([1e-3 * np.exp(-np.clip(t - end, 0, None) / 0.1), 5e-4 * np.exp(-np.clip(t - end, 0, None) / 0.3)])
    ts = _settle_time(t, err, end)
    expected = end + max(0.1 * math.log(1e-3 / SETTLE_TOL_RAD), 0.3 * math.log(5e-4 / SETTLE_TOL_RAD))
    assert ts == pytest.approx(expected, abs=2e-3)
    assert _settle_time(t, err * 1e3, end) is None                      # never inside the band


def test_sample_exact_definitions():
    """On coarse samples, where one sample or the interpolation shows: the 10 % and 90 %
    crossings of a ramp interpolated exactly between samples, the settling time the first sample
    after the last one outside the band, the RMS during the move, a one-sample torque."""
    t = np.arange(0.0, 1.01, 0.25)                       # 0, .25, .5, .75, 1
    ramp = np.clip(t / 0.8, 0, 1)                        # reaches 1 at 0.8 s: crossings at 0.08 and 0.72 s
    m = joint_metrics(t, ramp, 0.0, 1.0)
    assert m["rise_time_s"] == pytest.approx(0.72 - 0.08, abs=1e-12)
    y = np.array([0.0, 0.5, 1.1, 1.03, 1.01, 1.0, 1.0])
    ts = np.arange(7) * 0.1
    assert joint_metrics(ts, y, 0.0, 1.0)["settling_time_2pct_s"] == pytest.approx(0.4)     # last outside: 0.3 s
    v = np.array([3.0, -4.0, 0.0, 0.0])
    assert tip_metrics(np.arange(4.0), v)["rms_m"] == pytest.approx(math.sqrt(25 / 4))
    one = torque_metrics(np.array([0.0]), np.array([[0.2, -0.1]]))
    assert one["peak_nm"] == pytest.approx([0.2, 0.1]) and one["energy_n2m2s"] == 0.0


def test_boundaries_and_odd_samplings():
    """Crossings at either sample parity, a curve already past 10 % at its first sample or inside the
    band throughout, the final sample itself, a tail far from the target, the move's last sample
    excluded from the residual, irregular sampling of the torque energy, and joints kept apart."""
    t = np.arange(0.0, 1.01, 0.25)
    fast = np.clip(t / 0.5, 0, 1)                        # crossings at 0.05 s (index 1) and 0.45 s (index 2)
    assert joint_metrics(t, fast, 0.0, 1.0)["rise_time_s"] == pytest.approx(0.4, abs=1e-12)
    early = np.array([0.2, 0.6, 0.95, 1.0, 1.0])         # past 10 % at t = 0: t10 = t[0]
    assert joint_metrics(t, early, 0.0, 1.0)["rise_time_s"] == pytest.approx(0.25 + 0.3 / 0.35 * 0.25)
    inside = joint_metrics(t, np.array([0.99, 1.0, 1.01, 1.0, 0.995]), 0.0, 1.0)
    assert inside["settling_time_2pct_s"] == 0.0 and inside["final_rad"] == 0.995
    far = joint_metrics(np.arange(100.0), np.full(100, 0.3), 0.0, 1.0)
    assert far["steady_state_error_rad"] == pytest.approx(0.7) and far["settling_time_2pct_s"] is None
    tt = np.arange(20001) * 1e-4                          # t = 1 s exactly on the grid
    v = np.where(tt <= 1.0, 5e-3, 1e-3)                   # the move's last sample is 5 mm
    assert tip_metrics(tt, v, 1.0)["residual_peak_m"] == pytest.approx(1e-3)
    e = torque_metrics(np.array([0.0, 0.1, 0.3]), np.ones((3, 2)))["energy_n2m2s"]
    assert e == pytest.approx(2 * (0.1 + 0.2 + 0.2))      # the last interval repeats the one before
    assert torque_metrics(np.array([0.0, 0.5]), np.ones((2, 2)))["energy_n2m2s"] == pytest.approx(2 * 1.0)
    th = np.column_stack([np.full(5, 0.5), np.full(5, -0.2)])
    m = manoeuvre_metrics(t, th, np.zeros(5), np.zeros((5, 2)), (0.1, -0.6), (0.5, -0.2), 0.5)
    assert m["theta1"]["start_rad"] == 0.1 and m["theta2"]["start_rad"] == -0.6
    assert m["theta1"]["overshoot_pct"] == 0.0 and m["theta2"]["rise_time_s"] == 0.0


def test_the_last_survivors():
    """Three behaviours the mutation run showed unpinned: a no-move deviation below the target, a
    settle time between samples, and the last 5 % of a run whose length is no multiple of 20."""
    t = np.arange(0, 1.0, 1e-3)
    m = joint_metrics(t, 0.3 - 0.01 * np.sin(3 * t), 0.3, 0.3)
    assert m["peak_deviation_rad"] == pytest.approx(0.01 * np.sin(3 * t).max(), rel=1e-9)
    tt = np.arange(0, 2.0, 1e-3)
    assert tip_metrics(tt, np.ones_like(tt), 1.00005)["residual_peak_m"] == 1.0      # not on the grid
    y = np.linspace(0.0, 1.0, 101)                       # tail = y[95:], six samples
    assert joint_metrics(np.arange(101.0), y, 0.0, 2.0)["steady_state_error_rad"] == pytest.approx(2.0 - y[95:].mean())
