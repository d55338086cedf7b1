"""The evaluation report from hand-made rows whose every number is known: per controller and per
family, what succeeded, diverged, settled or was not run; medians and worsts over the right rows;
the worst case chosen in the stated order; what a workspace cell and a box show."""

import math
import types

import numpy as np
import pytest

from flexsim.evaluation.report import (box_values, plot_boxes, plot_workspace, report_markdown, summary_rows,
                                       workspace_cell, worst_case)
from flexsim.evaluation.rows import CaseRow


def _row(controller, family, i, **kw):
    ident = dict(controller=controller, controller_name=controller, controller_file=f"{controller}.npz",
                 family=family, fast=False, case_id=f"{family}-{i}")
    return CaseRow(**ident, **kw).to_dict()


def _ok(controller, family, i, settle, **kw):
    return _row(controller, family, i, stable=True, settled=True, within_limits=True, success=True,
                settling_after_move_s=settle, **kw)


ROWS = [
    _ok("a", "m", 0, 0.2, final_error_rad=1e-5, residual_tip_m=1e-4, tip_peak_m=2e-3, peak_torque_nm=0.1,
        energy_n2m2s=1.0, reference_added_s=0.1),
    _ok("a", "m", 1, 0.6, final_error_rad=3e-5, residual_tip_m=4e-4, tip_peak_m=1e-3, peak_torque_nm=0.3,
        energy_n2m2s=3.0, reference_added_s=0.2),
    _ok("a", "n", 0, 0.4, final_error_rad=2e-5, residual_tip_m=2e-4, tip_peak_m=3e-3, peak_torque_nm=0.2,
        energy_n2m2s=2.0, reference_added_s=0.0),
    # stable, within limits, never settled: its numbers count, its settling does not exist
    _row("a", "n", 1, stable=True, within_limits=True, final_error_rad=9e-4, residual_tip_m=1e-3, tip_peak_m=5e-3,
         peak_torque_nm=0.25, energy_n2m2s=10.0),
    # diverged: no metrics, its own column
    _row("a", "n", 2, diverged=True, diverged_at_s=0.5, error="diverged at t = 0.5 s"),
    # refused before its first step
    _row("a", "n", 3, error="no septic move within 0.2 N·m"),
    _ok("b", "m", 0, 0.3, final_error_rad=5e-6, residual_tip_m=5e-5, tip_peak_m=1e-3, peak_torque_nm=0.05,
        energy_n2m2s=0.5),
]


def _summary(controller, family):
    return next(s for s in summary_rows(ROWS) if s["controller"] == controller and s["family"] == family)


def test_summary_of_all_of_a_controllers_cases():
    s = _summary("a", None)
    assert (s["success"], s["cases"], s["diverged"], s["unsettled"], s["not_run"]) == (3, 6, 1, 1, 1)
    assert s["settling_median_s"] == pytest.approx(0.4)          # of 0.2, 0.6, 0.4
    assert s["settling_worst_s"] is None                          # one case never settled: no worst time
    assert s["final_error_worst_rad"] == 9e-4 and s["residual_tip_worst_m"] == 1e-3
    assert s["tip_peak_worst_m"] == 5e-3 and s["peak_torque_nm"] == 0.3
    assert s["added_worst_s"] == 0.2
    assert s["energy_median"] == pytest.approx(2.5)              # of 1, 3, 2, 10


def test_summary_per_family_takes_only_that_familys_rows():
    m = _summary("a", "m")
    assert (m["success"], m["cases"], m["diverged"], m["unsettled"], m["not_run"]) == (2, 2, 0, 0, 0)
    assert m["settling_median_s"] == pytest.approx(0.4) and m["settling_worst_s"] == 0.6
    assert m["final_error_worst_rad"] == 3e-5 and m["peak_torque_nm"] == 0.3 and m["energy_median"] == 2.0
    n = _summary("a", "n")
    assert (n["success"], n["cases"], n["diverged"], n["unsettled"], n["not_run"]) == (1, 4, 1, 1, 1)
    assert n["settling_median_s"] == 0.4 and n["settling_worst_s"] is None
    b = _summary("b", None)
    assert (b["success"], b["cases"], b["diverged"]) == (1, 1, 0) and b["settling_worst_s"] == 0.3
    assert b["added_worst_s"] is None                             # no row of b says what shaping added
    order = [(s["controller"], s["family"]) for s in summary_rows(ROWS)]
    assert order == [("a", None), ("b", None), ("a", "m"), ("a", "n"), ("b", "m")]


def test_a_family_without_values_reports_none_not_zero():
    only = [_row("c", "x", 0, diverged=True, error="diverged")]
    s = summary_rows(only)[0]
    assert s["settling_median_s"] is None and s["settling_worst_s"] is None and s["energy_median"] is None
    assert s["final_error_worst_rad"] is None and s["peak_torque_nm"] is None
    assert (s["diverged"], s["unsettled"], s["not_run"]) == (1, 0, 0)


def test_report_lines_say_what_failed_and_the_numbers_in_their_units():
    md = report_markdown(ROWS, types.SimpleNamespace(name="hand", cases=[1, 2, 3, 4, 5, 6]))
    assert md.startswith("# Evaluation of suite 'hand' (6 cases per controller)")
    cells = {tuple(c.strip() for c in ln.strip("|").split("|")[:2]): [c.strip() for c in ln.strip("|").split("|")]
             for ln in md.splitlines() if ln.startswith("| a |") or ln.startswith("| b |")}
    a = cells[("a", "**all**")]
    assert a[2:] == ["3/6", "1", "0.4", "1 not settled, 1 not run", "0.0009", "1", "5", "0.2", "0.3", "2.5"]
    assert cells[("a", "m")][2:6] == ["2/2", "0", "0.4", "0.6"]
    assert cells[("b", "**all**")][7] == "0.05"                    # residual tip in mm
    assert "not run" not in "".join(cells[("a", "m")])


def test_fast_path_lines_and_files_in_the_report():
    fast = [{"controller": "a", "timestep_s": 1e-4, "cases": ["m-0", "n-0"], "max_theta_diff_rad": 1.234e-5,
             "max_tip_diff_rel": 0.0012, "max_settling_diff_s": None, "agree": False}]
    md = report_markdown(ROWS, types.SimpleNamespace(name="s", cases=[1]), fast=fast, files=["out/box.png"])
    assert ("Fast path for a (MuJoCo `discrete`, 0.0001 s steps) against the accurate path on m-0, n-0: joint angles "
            "within 1.2e-05 rad, tip deflection within 0.12 % of its peak, settling times within — s, same "
            "outcomes: NO.") in md
    assert "numerical damping" in md and md.rstrip().endswith("Files: [box.png](out/box.png)")
    assert "Fast path" not in report_markdown(ROWS, types.SimpleNamespace(name="s", cases=[1]))


def test_the_report_says_which_controllers_compensate_friction():
    md = report_markdown(ROWS, types.SimpleNamespace(name="s", cases=[1]), friction_compensation={"a": (2e-3, 1e-3)})
    assert ("Coulomb friction compensation at rest (flexsim.sim.friction_compensation; in the MuJoCo runs only, the linear "
            "twin has neither it nor the friction): a from 2 / 1 mN·m.") in md
    assert "friction compensation" not in report_markdown(ROWS, types.SimpleNamespace(name="s", cases=[1]))


def test_the_worst_case_order():
    assert worst_case(ROWS, "nobody") is None
    assert worst_case(ROWS, "a")["case_id"] == "n-2"              # diverged first
    stable = [r for r in ROWS if r["case_id"] != "n-2" or r["controller"] != "a"]
    # n-3 was refused before its first step ("not run"): nothing ran, so it is never the worst case
    # to record (its re-run would be refused again); the unsettled n-1 is
    assert worst_case(stable, "a")["case_id"] == "n-1"
    over = _row("a", "m", 7, stable=True, settled=True, within_limits=False, settling_after_move_s=0.1,
                final_error_rad=1e-6)
    rest = [r for r in stable if r["case_id"] != "n-3"]
    assert worst_case(rest + [over], "a")["case_id"] == "m-7"     # over the budget before unsettled
    assert worst_case(rest, "a")["case_id"] == "n-1"              # unsettled before any settled one
    big = _row("a", "n", 8, stable=True, within_limits=True, final_error_rad=5e-3)
    assert worst_case(rest + [big], "a")["case_id"] == "n-8"      # of the unsettled: the largest final error
    nan = _row("a", "n", 9, stable=True, within_limits=True, final_error_rad=math.nan)
    assert worst_case(rest + [big, nan], "a")["case_id"] == "n-9"  # a non-finite error is the worst
    settled = [r for r in rest if r["settled"]]
    assert worst_case(settled, "a")["case_id"] == "m-1"           # of the settled: the longest settling


def test_what_a_workspace_cell_shows():
    ok, unsettled, gone = ROWS[0], ROWS[3], ROWS[4]
    assert workspace_cell(ok) == (0.2, None)
    assert workspace_cell(ok, "tip") == (pytest.approx(0.1), None)            # mm
    assert workspace_cell(unsettled) == (None, "unsettled")                   # no settling time
    assert workspace_cell(unsettled, "tip") == (pytest.approx(1.0), None)     # its residual tip still shows
    assert workspace_cell(gone) == (None, "✗") and workspace_cell(gone, "tip") == (None, "✗")
    over = _row("a", "m", 7, stable=True, settled=True, within_limits=False, settling_after_move_s=0.1)
    assert workspace_cell(over) == (None, "limit")


def test_box_values_are_the_finite_values_of_one_controller():
    assert box_values(ROWS, "a", "settling_after_move_s") == [0.2, 0.6, 0.4]
    assert box_values(ROWS, "a", "residual_tip_m", 1e3) == pytest.approx([0.1, 0.4, 0.2, 1.0])
    assert box_values(ROWS + [_row("b", "m", 1, stable=True, within_limits=True, final_error_rad=math.inf)],
                      "b", "final_error_rad") == [5e-6]


def test_the_figures_are_written(tmp_path):
    from flexsim.evaluation.suite import load_suite

    plot_boxes(ROWS, tmp_path / "box.png")
    assert (tmp_path / "box.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    suite = load_suite()
    assert plot_workspace(ROWS, suite, tmp_path / "w.png") is False           # no workspace case among the rows
    ws = [c for c in suite.cases if suite.kinds[c.family] == "workspace"][:3]
    rows = [_ok("a", c.family, i, 0.3 + 0.1 * i, residual_tip_m=1e-4) | {"case_id": c.case_id}
            for i, c in enumerate(ws)]
    assert plot_workspace(rows, suite, tmp_path / "w.png", "tip") is True
    assert (tmp_path / "w.png").stat().st_size > 1000


@pytest.fixture
def drawn(monkeypatch):
    """The figures the report draws, kept open for reading instead of saved."""
    import flexsim.io.plots

    figures = []
    monkeypatch.setattr(flexsim.io.plots, "save_figure", lambda fig, path: figures.append(fig))
    yield figures
    for f in figures:
        flexsim.io.plots.plt.close(f)


def test_the_box_panels_hold_each_metric_in_its_unit(drawn):
    slow_b = _row("b", "m", 1, stable=True, within_limits=True, final_error_rad=1e-3)
    plot_boxes(ROWS + [slow_b], "box.png")
    axes = drawn[0].axes
    assert [ax.get_yscale() for ax in axes] == ["linear", "log", "log", "log"]
    assert axes[0].get_title() == "settling time (s)\nnot settled: a 3, b 1"     # unsettled, diverged, not run
    assert [t.get_text() for t in axes[0].get_xticklabels()] == ["a", "b"]
    # each box's median line sits at the median of that controller's values, in the panel's unit
    medians = {ax.get_title().split("\n")[0]: [ln.get_ydata()[0] for ln in ax.lines if ln.get_color() == "C1"]
               for ax in axes}
    assert medians["settling time (s)"] == pytest.approx([0.4, 0.3])
    assert medians["residual tip vibration (mm)"] == pytest.approx([0.3, 0.05])
    assert medians["peak torque (N·m)"] == pytest.approx([0.225, 0.05])
    assert medians["final error (rad)"] == pytest.approx([2.5e-5, (5e-6 + 1e-3) / 2])


def test_the_workspace_map_puts_each_case_in_its_cell(drawn):
    """Cells by start θ2 (columns) and move (rows), per controller and workspace family, each
    case's own value; failures marked on their own cell; the titles and ticks say what is where."""
    from flexsim.evaluation.suite import load_suite

    suite = load_suite()
    fam = next(f for f, k in suite.kinds.items() if k == "workspace")
    cases = [c for c in suite.cases if c.family == fam]
    other = next(c for c in suite.cases if c.family != fam and suite.kinds[c.family] == "workspace")
    rows = []
    for i, c in enumerate(cases):
        if i == 1:
            continue                                                   # a case without a row: an empty cell
        if i == 2:
            rows.append(_row("a", fam, i, diverged=True, error="diverged") | {"case_id": c.case_id})
            continue
        rows.append(_ok("a", fam, i, 0.01 * (i + 1), residual_tip_m=1e-4) | {"case_id": c.case_id})
    rows.append(_ok("a", other.family, 0, 9.0) | {"case_id": other.case_id})
    plot_workspace(rows, suite, "w.png")
    fig = drawn[0]
    ax = next(a for a in fig.axes if a.get_title() == f"a — {fam}")
    grid = ax.images[0].get_array()
    th2 = [int(t.get_text()) for t in ax.get_xticklabels()]
    sizes = [t.get_text() for t in ax.get_yticklabels()]
    for i, c in enumerate(cases):
        a_, b_ = sizes.index(f"{c.profile} Δ({round(math.degrees(c.target_rad[0] - c.start_rad[0]))}°, "
                             f"{round(abs(math.degrees(c.target_rad[1] - c.start_rad[1])))}°)"), \
            th2.index(round(math.degrees(c.start_rad[1])))
        if i in (1, 2):
            assert np.ma.is_masked(grid[a_, b_]) or math.isnan(grid[a_, b_])
        else:
            assert grid[a_, b_] == pytest.approx(0.01 * (i + 1))      # its own value, not another family's
    c2 = cases[2]
    a2 = sizes.index(f"{c2.profile} Δ({round(math.degrees(c2.target_rad[0] - c2.start_rad[0]))}°, "
                     f"{round(abs(math.degrees(c2.target_rad[1] - c2.start_rad[1])))}°)")
    b2 = th2.index(round(math.degrees(c2.start_rad[1])))
    assert [p.get_xy() for p in ax.patches] == [(b2 - 0.5, a2 - 0.5)]             # the mark on its own cell
    assert [(t.get_position(), t.get_color()) for t in ax.texts] == [((b2, a2), "white")]
    assert [t.get_text() for t in ax.texts] == ["✗"]
    assert "settling time" in fig._suptitle.get_text()
