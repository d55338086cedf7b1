"""The fast path of an evaluation (MuJoCo's ``discrete`` integrator at 1 ms) earns its place: a few
cases per controller on both paths, the differences measured, and the fast path refused where it
changes an outcome or differs by more than a stated error."""

from __future__ import annotations

import numpy as np

from flexsim.errors import SpecError
from flexsim.evaluation.cases import FAST_TIMESTEP_S, case_run
from flexsim.evaluation.suite import Suite

__all__ = ["FAST_TIMESTEP_S", "FAST_MAX_THETA_DIFF_RAD", "FAST_MAX_TIP_DIFF_REL", "fast_path_error", "check_fast_path"]


def fast_path_error(controller, suite: Suite, ncases=3):
    """What ``--fast`` costs for ``controller``: ``ncases`` cases spread over the suite, run on
    both paths. Returns a dict: the largest joint-angle difference (rad), the largest tip
    deflection difference over the largest tip deflection, the largest settling-time difference
    (s), and ``agree``: whether every case has the same outcome (stable, settled, success) on both
    paths — the fast path is only a valid stand-in where it does."""
    from flexsim.io.controller_files import controller_id
    from flexsim.sim.mujoco_loop import run_closed_loops
    from flexsim.evaluation.rows import _row_values

    cases = suite.cases[::max(1, len(suite.cases) // ncases)][:ncases]
    acc = run_closed_loops([case_run(controller, c, suite.arm_spec, False) for c in cases])
    fst = run_closed_loops([case_run(controller, c, suite.arm_spec, True) for c in cases])
    dth, dtip, dsettle, disagree = 0.0, 0.0, 0.0, []
    for c, a, f in zip(cases, acc, fst):
        n = min(len(a.theta), len(f.theta))
        dth = max(dth, float(np.abs(a.theta[:n] - f.theta[:n]).max()))
        dtip = max(dtip, float(np.abs(a.v_tip[:n] - f.v_tip[:n]).max() / max(np.abs(a.v_tip).max(), 1e-12)))
        ra, rf = _row_values(c, a), _row_values(c, f)
        if any(ra[k] != rf[k] for k in ("stable", "settled", "success")):
            disagree.append(c.case_id)
        if ra["settling_after_move_s"] is not None and rf["settling_after_move_s"] is not None:
            dsettle = max(dsettle, abs(ra["settling_after_move_s"] - rf["settling_after_move_s"]))
    return {"cases": [c.case_id for c in cases], "controller": controller_id(controller),
            "timestep_s": fst[0].info["timestep_s"], "max_theta_diff_rad": dth, "max_tip_diff_rel": dtip,
            "max_settling_diff_s": dsettle, "agree": not disagree, "disagree": disagree}


#: What the fast path may differ from the accurate one by, on the cases it is checked on: the
#: joint angles within 5e-4 rad (three settling bands), the tip within 5 % of its peak.
FAST_MAX_THETA_DIFF_RAD = 5e-4
FAST_MAX_TIP_DIFF_REL = 0.05


def check_fast_path(controllers, suite: Suite, report=None):
    """``--fast`` must earn its place: :func:`fast_path_error` for every controller (each result
    passed to ``report`` as it comes); raises :class:`SpecError` naming the controllers whose
    outcomes change on the fast path. Returns the measurements."""
    measured = []
    for c in controllers:
        e = fast_path_error(c, suite)
        measured.append(e)
        if report:
            report(e)
    refused = [e["controller"] for e in measured if not e["agree"]]
    if refused:
        raise SpecError("the fast path is not a valid stand-in for " + ", ".join(refused) + ": on the discrete "
                        "integrator a case ends differently from the accurate path (stable/settled); evaluate "
                        "it on the accurate path")
    off = [e for e in measured if e["max_theta_diff_rad"] > FAST_MAX_THETA_DIFF_RAD
           or e["max_tip_diff_rel"] > FAST_MAX_TIP_DIFF_REL]
    if off:
        e = off[0]
        raise SpecError(f"the fast path is off by {e['max_theta_diff_rad']:.2g} rad in the joint angles and "
                        f"{100 * e['max_tip_diff_rel']:.2g} % of the tip peak for {e['controller']} (at most "
                        f"{FAST_MAX_THETA_DIFF_RAD:g} rad and {100 * FAST_MAX_TIP_DIFF_REL:g} %): evaluate on the "
                        f"accurate path")
    return measured
