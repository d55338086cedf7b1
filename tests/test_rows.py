"""What an evaluation row says, value by value, on hand-made traces whose every answer is known:
settling after the move (or after the pulse), to the sample; residual tip after the end only; the
peak over the run; time at the torque limit; energy; final error at the trace's end; a diverged
run's row carrying no metric at all."""

import types

import numpy as np
import pytest

from flexsim.evaluation.rows import SETTLE_TOL_RAD, CaseRow, _row_values, _settle_time

RATE = 1000.0


def _trace(err1, err2=None, v_tip=None, torque=None, end=0.3, pulse=None, added=0.0, stable=True, ff=None):
    t = np.arange(len(err1)) / RATE
    ref = np.full((t.size, 2), 0.5)
    err = np.column_stack([err1, np.zeros(t.size) if err2 is None else err2])
    ref_spec = types.SimpleNamespace(end_time_s=end, added_s=added)
    dist = None if pulse is None else types.SimpleNamespace(start_s=pulse[0], duration_s=pulse[1])
    return types.SimpleNamespace(reference_spec=ref_spec, options=types.SimpleNamespace(disturbance=dist),
                                 reference=ref, theta=ref - err, time_s=t,
                                 v_tip=np.zeros(t.size) if v_tip is None else v_tip,
                                 torque=np.zeros((t.size, 2)) if torque is None else torque,
                                 linear={"theta": ref - 2 * err}, stable=stable, message="diverged at …",
                                 feedforward=ff)


def _case(limit=None):
    return types.SimpleNamespace(torque_limit_nm=limit, rate_hz=RATE)


def test_settling_is_measured_after_the_move_to_the_sample():
    err = np.full(2000, 1e-2)
    err[700:] = 1e-5                                         # in the band from sample 700 on
    row = _row_values(_case(), _trace(err, end=0.3))
    assert row["settled"] and row["settling_after_move_s"] == pytest.approx(0.7 - 0.3, abs=1e-12)
    err2 = np.full(2000, 1e-5)
    err2[:1200] = -1e-2                                      # the elbow settles later, from below
    row = _row_values(_case(), _trace(err, err2, end=0.3))
    assert row["settling_after_move_s"] == pytest.approx(1.2 - 0.3, abs=1e-12)
    early = np.full(2000, 1e-5)                             # in the band all along: settled at the end
    assert _row_values(_case(), _trace(early, end=0.3))["settling_after_move_s"] == pytest.approx(0.0, abs=1e-12)


def test_the_band_is_strict_and_the_last_sample_counts():
    t = np.arange(100) / RATE
    err = np.full((100, 2), 0.0)
    err[50, 0] = SETTLE_TOL_RAD                              # at the band's edge: outside
    assert _settle_time(t, err, 0.0) == pytest.approx(0.051)
    err[50, 0] = 0.999 * SETTLE_TOL_RAD
    assert _settle_time(t, err, 0.0) == pytest.approx(0.0)
    err[-1, 1] = 1.0                                         # out again at the very end: not settled
    assert _settle_time(t, err, 0.0) is None
    row = _row_values(_case(), _trace(np.r_[np.zeros(1999), 1e-3]))
    assert not row["settled"] and row["settling_after_move_s"] is None and not row["success"]


def test_after_a_pulse_settling_counts_from_the_pulses_end():
    err = np.full(2000, 1e-2)
    err[900:] = 0.0
    row = _row_values(_case(), _trace(err, end=0.0, pulse=(0.2, 0.3)))     # the pulse ends at 0.5 s
    assert row["settling_after_move_s"] == pytest.approx(0.9 - 0.5, abs=1e-12)


def test_tip_final_error_torque_and_energy_are_what_the_trace_holds():
    n = 2000
    v = np.zeros(n)
    v[100] = -5e-3                                           # during the move: the peak, not residual
    v[600] = 2e-4                                            # after the move (end 0.3 s): residual
    v[300] = 1e-3                                            # at the end itself: not yet residual
    tau = np.zeros((n, 2))
    tau[10:20, 0] = 0.2                                      # 10 samples at the limit
    tau[30, 1] = -0.1998
    tau[40, 1] = 0.1                                         # below the limit's 0.999
    err = np.full(n, 1e-5)
    err[-1] = -3e-5
    row = _row_values(_case(0.2), _trace(err, v_tip=v, torque=tau, end=0.3, added=0.18, ff=np.zeros((n, 2))))
    assert row["tip_peak_m"] == pytest.approx(5e-3) and row["residual_tip_m"] == pytest.approx(2e-4)
    assert row["time_at_limit_s"] == pytest.approx(11 / RATE)
    assert row["peak_torque_nm"] == pytest.approx(0.2) and row["within_limits"]
    assert row["energy_n2m2s"] == pytest.approx((10 * 0.04 + 0.1998**2 + 0.01) / RATE)
    assert row["final_error_rad"] == pytest.approx(3e-5)
    assert row["linear_final_error_rad"] == pytest.approx(6e-5)
    assert row["reference_end_s"] == 0.3 and row["reference_added_s"] == 0.18 and row["feedforward"] is True
    assert row["success"]


@pytest.mark.parametrize("peak,within", [(0.2 * (1 + 1e-10), True), (0.2 * 1.001, False), (0.25, False)])
def test_within_limits_allows_rounding_only(peak, within):
    tau = np.zeros((2000, 2))
    tau[5] = peak
    row = _row_values(_case(0.2), _trace(np.zeros(2000), torque=tau))
    assert row["within_limits"] is within and row["success"] is within


def test_without_a_budget_no_time_at_limit_and_no_limit_check():
    tau = np.full((2000, 2), 50.0)
    row = _row_values(_case(None), _trace(np.zeros(2000), torque=tau))
    assert row["within_limits"] and row["time_at_limit_s"] == 0.0


def test_a_diverged_run_has_its_time_and_no_metric():
    row = _row_values(_case(0.2), _trace(np.zeros(1234), stable=False))
    assert row["diverged"] and not row["stable"] and not row["success"]
    assert row["diverged_at_s"] == pytest.approx(1.234) and row["error"] == "diverged at …"
    metrics = ("settling_after_move_s", "final_error_rad", "residual_tip_m", "tip_peak_m", "peak_torque_nm",
               "energy_n2m2s", "linear_final_error_rad", "time_at_limit_s")
    assert all(row[k] is None for k in metrics) and not row["settled"] and not row["within_limits"]


def test_the_edges_of_each_definition():
    # in the band only from the move's end: settled at once (settling time 0), not before the end
    err = np.r_[np.full(300, 1e-2), np.full(1700, 1e-5)]
    assert _row_values(_case(), _trace(err, end=0.3))["settling_after_move_s"] == pytest.approx(0.0, abs=1e-12)
    # the torque limit counts from 0.999 of the budget, the check allows rounding (1e-9) only
    tau = np.zeros((2000, 2))
    tau[5, 0], tau[6, 0] = 0.1995, 0.2 * (1 + 1e-9)
    row = _row_values(_case(0.2), _trace(np.zeros(2000), torque=tau))
    assert row["time_at_limit_s"] == pytest.approx(1 / RATE) and row["within_limits"]
    # a trace that ends before the move does: no residual to speak of
    short = _row_values(_case(), _trace(np.zeros(301), end=0.3))         # its last sample at the end exactly
    assert short["residual_tip_m"] is None and short["tip_peak_m"] == 0.0
    # the linear twin's final error is taken at the end of a moving reference
    r = _trace(np.zeros(2000))
    r.reference = r.reference + np.linspace(0, 1, 2000)[:, None]
    r.theta = r.reference.copy()
    r.linear = {"theta": r.reference - 1e-4}
    assert _row_values(_case(), r)["linear_final_error_rad"] == pytest.approx(1e-4)
    # a reference that was not shaped added nothing
    plain = _trace(np.zeros(2000))
    plain.reference_spec = types.SimpleNamespace(end_time_s=0.3)
    assert _row_values(_case(), plain)["reference_added_s"] == 0.0


def test_every_row_has_every_field_of_the_typed_row():
    # the settled, the unsettled and the diverged run: each row is a whole CaseRow once named
    ident = dict(controller="c", controller_name="c", controller_file="c.npz", case_id="x-000", family="x", fast=False)
    err = np.full(1000, 1e-2)
    err[500:] = 0.0
    for trace in (_trace(err), _trace(np.full(1000, 1e-2)), _trace(err, stable=False)):
        row = CaseRow(**ident, **_row_values(_case(), trace)).to_dict()
        assert CaseRow.from_dict(row).to_dict() == row
    with pytest.raises(ValueError, match="success"):
        CaseRow(**ident, success=True, stable=True, settled=False, within_limits=True)
    with pytest.raises(ValueError, match="missing.*settling_after_move_s"):
        CaseRow.from_dict({k: v for k, v in row.items() if k != "settling_after_move_s"})


def test_the_report_counts_diverged_unsettled_and_not_run_apart():
    from flexsim.evaluation.report import summary_rows

    ident = dict(controller="c", controller_name="c", controller_file="c.npz", family="x", fast=False)
    ok = CaseRow(**ident, case_id="x-0", stable=True, settled=True, within_limits=True, success=True,
                 settling_after_move_s=0.4).to_dict()
    slow = CaseRow(**ident, case_id="x-1", stable=True, within_limits=True).to_dict()
    gone = CaseRow(**ident, case_id="x-2", diverged=True, diverged_at_s=0.3, error="diverged at t = 0.3 s").to_dict()
    refused = CaseRow(**ident, case_id="x-3", error="no septic move within 0.2 N·m").to_dict()
    total = next(s for s in summary_rows([ok, slow, gone, refused]) if s["family"] is None)
    assert (total["success"], total["diverged"], total["unsettled"], total["not_run"]) == (1, 1, 1, 1)
    assert total["settling_median_s"] == 0.4 and total["settling_worst_s"] is None


def test_the_report_table_gives_each_number_in_its_columns_unit():
    import types

    from flexsim.evaluation.report import report_markdown

    ident = dict(controller="c", controller_name="c", controller_file="c.npz", family="x", fast=False)
    row = CaseRow(**ident, case_id="x-0", stable=True, settled=True, within_limits=True, success=True,
                  settling_after_move_s=0.4, final_error_rad=2e-5, residual_tip_m=2.5e-4, tip_peak_m=1.5e-3,
                  reference_added_s=0.18, peak_torque_nm=0.03, energy_n2m2s=7e-4).to_dict()
    md = report_markdown([row], types.SimpleNamespace(name="s", cases=[1]))
    line = next(ln for ln in md.splitlines() if ln.startswith("| c | **all** |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    # success, diverged, settling median and worst (s), final error (rad), residual tip and tip
    # during the move (mm), shaping added (s), peak torque (N·m), energy
    assert cells[2:] == ["1/1", "0", "0.4", "0.4", "2e-05", "0.25", "1.5", "0.18", "0.03", "0.0007"]
