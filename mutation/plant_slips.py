"""Plant one plausible slip at a time in a scratch copy of the project and say which tests fail.

Issue 19's bug kinds, each with slips a careful engineer could make (a changed line, confirmed to
change behaviour), and the test files that should catch them. For every slip: copy the checkout,
apply the slip (the exact text must be found: a slip that no longer applies is reported, not
skipped), run the tests, list the failing ones, and throw the copy away. The checkout you run it
from is never touched.

    .venv/bin/python mutation/plant_slips.py            # every slip (a few minutes, 2 cores)
    .venv/bin/python mutation/plant_slips.py --only metrics,atomic

A slip that no test catches exits 1.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (kind, what the slip does, file, exact text, replacement, test files)
SLIPS = [
    ("rows", "every noisy case of a family gets the family's seed", "flexsim/evaluation/suite.py",
     "case_seed = int(rng.integers(0, 2**31 - 1))", "case_seed = int(seed)",
     ["tests/test_slip_kinds.py"]),
    ("rows", "a controller file is keyed by its path, not its contents", "flexsim/evaluation/runner.py",
     "return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]",
     "return hashlib.sha256(str(path).encode()).hexdigest()[:16]",
     ["tests/test_slip_kinds.py"]),
    ("rows", "success without 'settled'", "flexsim/evaluation/rows.py",
     'row["success"] = bool(row["stable"] and row["within_limits"] and row["settled"])',
     'row["success"] = bool(row["stable"] and row["within_limits"])',
     ["tests/test_slip_kinds.py", "tests/test_rows.py"]),
    ("rows", "rows written with NaN (Python's json accepts it)", "flexsim/strict_json.py",
     "return json.dumps(strict(o), allow_nan=False, **kwargs)", "return json.dumps(o, **kwargs)",
     ["tests/test_slip_kinds.py"]),
    ("metrics", "the 2 % settling band is 5 %", "flexsim/sim/metrics.py",
     "def joint_metrics(t, y, start, target, settle_band=0.02):",
     "def joint_metrics(t, y, start, target, settle_band=0.05):",
     ["tests/test_metrics.py"]),
    ("metrics", "the final angle read at the start of the trace", "flexsim/sim/metrics.py",
     '"final_rad": float(y[-1])', '"final_rad": float(y[0])',
     ["tests/test_metrics.py"]),
    ("metrics", "a row's final error read at the first sample", "flexsim/evaluation/rows.py",
     "final_error_rad=float(err[-1].max())", "final_error_rad=float(err[0].max())",
     ["tests/test_rows.py", "tests/test_slip_kinds.py"]),
    ("metrics", "settling measured from t = 0, not from the move's end", "flexsim/evaluation/rows.py",
     "np.any(err >= SETTLE_TOL_RAD, axis=1) | (t < after_s)", "np.any(err >= SETTLE_TOL_RAD, axis=1)",
     ["tests/test_rows.py", "tests/test_slip_kinds.py"]),
    ("grid", "the grid ignores the payload", "flexsim/linear/loop_analysis.py",
     "changes = dict(payload_mass_kg=payload_kg, **links)", "changes = dict(**links)",
     ["tests/test_margins.py", "tests/test_loop_analysis.py"]),
    ("grid", "the grid ignores the stiffness factor", "flexsim/linear/loop_analysis.py",
     '"youngs_modulus_pa": link.youngs_modulus_pa * e_factor', '"youngs_modulus_pa": link.youngs_modulus_pa',
     ["tests/test_margins.py", "tests/test_loop_analysis.py"]),
    ("grid", "modes 1 and 2 may take the same closed-loop pole", "flexsim/linear/loop_analysis.py",
     "p = upper.pop(i)", "p = upper[i]",
     ["tests/test_loop_analysis.py"]),
    ("grid", "a mode takes the first upper pole, not the nearest", "flexsim/linear/loop_analysis.py",
     "i = int(np.argmin([abs(abs(p) - w) for p in upper]))", "i = 0",
     ["tests/test_loop_analysis.py"]),
    ("acceptance", "verification's bound tolerance 100 × too loose", "flexsim/synthesis/verify.py",
     "gamma > gamma_bound * (1 + BOUND_TOLERANCE) + 1e-9", "gamma > gamma_bound * (1 + 100 * BOUND_TOLERANCE) + 1e-9",
     ["tests/test_slip_kinds.py", "tests/test_verify.py"]),
    ("acceptance", "a tuned design that missed grid points is accepted", "flexsim/design/arm_synthesis.py",
     'if not info["grid_met"]:', "if False:",
     ["tests/test_slip_kinds.py"]),
    ("atomic", "a text file written in place", "flexsim/atomic.py",
     '    with atomic_path(path) as tmp:\n        Path(tmp).write_text(text, encoding="utf-8")',
     '    Path(path).write_text(text, encoding="utf-8")',
     ["tests/test_slip_kinds.py"]),
    ("recording", "the y-flip to rerun's view lost", "flexsim/io/record.py",
     "out[..., 1] *= -1.0", "out[..., 1] *= 1.0",
     ["tests/test_planted_bugs.py"]),
    ("recording", "the true-scale view drawn magnified", "flexsim/io/record.py",
     'send_shapes(rec, "arm/mujoco", r.shape_time_s, r.shape_xy, mj',
     'send_shapes(rec, "arm/mujoco", r.shape_time_s, magnify_deflection(r.shape_xy, magnify), mj',
     ["tests/test_planted_bugs.py"]),
    ("arm", "every controller runs on the damped paper preset", "flexsim/io/controller_record.py",
     "    from .spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH\n\n    if runs_on:",
     "    from .spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH\n\n    return DAMPED_ARM_SPEC_PATH\n    if runs_on:",
     ["tests/test_slip_kinds.py", "tests/test_methods.py"]),
    ("arm", "the arm a record states ignored (the method's rule decides)", "flexsim/io/controller_record.py",
     "    if runs_on:\n", "    if False:\n",
     ["tests/test_slip_kinds.py", "tests/test_methods.py"]),
    ("arm", "a disturbance's two joint torques swapped", "flexsim/sim/mujoco_loop.py",
     "return on[:, None] * np.asarray(self.torque_nm, float)[None, :]",
     "return on[:, None] * np.asarray(self.torque_nm, float)[None, ::-1]",
     ["tests/test_slip_kinds.py"]),
    # Issue 32's surviving kinds. choice: a function that picks one of several candidates, tested
    # where the candidates differ.
    ("choice", "a case refused before its first step can be the worst case to record", "flexsim/evaluation/report.py",
     'sel = [r for r in rows if r["controller"] == controller and not _not_run(r)]',
     'sel = [r for r in rows if r["controller"] == controller]',
     ["tests/test_report.py"]),
    ("choice", "the Gym budget is the stronger motor's, not the weaker's", "flexsim/envs/flexible_arm.py",
     "return float(min(limits))", "return float(max(limits))",
     ["tests/test_gym_env.py"]),
    ("choice", "the rate check reads the first case, not the slowest", "flexsim/evaluation/runner.py",
     "slow = min(suite.cases, key=lambda c: c.rate_hz, default=None)",
     "slow = suite.cases[0] if suite.cases else None",
     ["tests/test_cli_errors.py", "tests/test_evaluate.py"]),
    ("choice", "a control-law object without a record runs on the damped preset", "flexsim/io/controller_record.py",
     "if method in OBJECT_METHODS:", 'if method == "user":',
     ["tests/test_own_controllers.py", "tests/test_methods.py"]),
    ("choice", "the robust search keeps the earlier of two rounds that miss as few", "flexsim/design/robust_design.py",
     '''len(history[i]["spread_misses"]),
                                                   -i))''', '''len(history[i]["spread_misses"]),
                                                   i))''',
     ["tests/test_robust_design.py"]),
    ("choice", "the robust search ranks spread misses before grid misses", "flexsim/design/robust_design.py",
     'key=lambda i: (len(history[i]["grid_misses"]), len(history[i]["spread_misses"]),',
     'key=lambda i: (len(history[i]["spread_misses"]), len(history[i]["grid_misses"]),',
     ["tests/test_robust_design.py"]),
    ("choice", "on a rig, a case's own smaller budget is ignored", "flexsim/sim/mujoco_loop.py",
     "return tuple(min(own, r) for r in rig)", "return tuple(r for r in rig)",
     ["tests/test_rig.py"]),
    # sign: a derived signal whose two paths share code, or whose exposing path is not tested.
    ("sign", "the observed tip rate is the backward difference reversed", "flexsim/envs/episode.py",
     "(self.v_meas - self.v_prev) / self.dt", "(self.v_prev - self.v_meas) / self.dt",
     ["tests/test_gym_env.py"]),
    ("sign", "the feedforward's Coulomb term pushes with the motion's friction, not against it", "flexsim/motion/feedforward.py",
     "tau + np.asarray(act.joint_damping_nms_rad) * v + np.asarray(act.coulomb_nm)",
     "tau + np.asarray(act.joint_damping_nms_rad) * v - np.asarray(act.coulomb_nm)",
     ["tests/test_feedforward.py", "tests/test_rig.py"]),
    ("sign", "the root strain extrapolated with the second hinge's sign flipped", "flexsim/model/sensing.py",
     "return 1.5 * c, -0.5 * c", "return 1.5 * c, 0.5 * c",
     ["tests/test_rig.py"]),
    # state: what a reset clears, what a lookup finds at its edges.
    ("state", "the vector environment's reset keeps the ended arms' restart flags", "flexsim/envs/vector.py",
     "        self._ended[:] = False\n", "",
     ["tests/test_gym_env.py"]),
    ("state", "before the first delayed readings arrive, the controller reads zeros, not the arm at rest",
     "flexsim/model/sensing.py",
     "self.history = np.repeat(values[None], self.dmax + 1, axis=0)",
     "self.history = np.zeros((self.dmax + 1,) + values.shape)",
     ["tests/test_rig.py"]),
    ("state", "one step past the episode's last sample is taken", "flexsim/envs/flexible_arm.py",
     "if ep.failed or ep.k >= ep.nsamples:", "if ep.failed or ep.k > ep.nsamples:",
     ["tests/test_gym_env.py"]),
]


def _copy():
    d = Path(tempfile.mkdtemp(prefix="flexsim-slip-"))
    ignore = shutil.ignore_patterns(".venv", ".git", "runs", "site", "__pycache__", "*.sqlite", ".pytest_cache")
    shutil.copytree(ROOT, d / "repo", ignore=ignore, symlinks=True)
    # the copy's tests find ../shared the way the checkout's do
    shared = ROOT.parent / "shared"
    if shared.exists():
        os.symlink(shared, d / "shared")
    return d


def plant(kind, what, path, old, new, tests):
    """Apply one slip in a fresh copy, run ``tests``; returns (applied, failing test ids)."""
    d = _copy()
    try:
        f = d / "repo" / path
        text = f.read_text()
        if text.count(old) != 1:
            return False, []
        f.write_text(text.replace(old, new))
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(d / "repo"))
        out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", *tests], cwd=d / "repo", env=env, capture_output=True, text=True)
        failing = re.findall(r"^FAILED (\S+)", out.stdout, flags=re.M)
        if out.returncode not in (0, 1):                 # an import error or no test run: the slip broke loading
            failing = failing or [f"(pytest exit {out.returncode}: {out.stdout.strip().splitlines()[-1:]})"]
        return True, failing
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", metavar="KIND,...", help="only these kinds (" + ", ".join(sorted({s[0] for s in SLIPS})) + ")")
    args = p.parse_args(argv)
    kinds = set(args.only.split(",")) if args.only else None
    missed = 0
    print("| kind | planted slip | file | failing tests |\n|---|---|---|---|")
    for kind, what, path, old, new, tests in SLIPS:
        if kinds and kind not in kinds:
            continue
        t0 = time.perf_counter()
        applied, failing = plant(kind, what, path, old, new, tests)
        if not applied:
            missed += 1
            verdict = "NOT APPLIED: the text is no longer in the file (update the slip)"
        elif not failing:
            missed += 1
            verdict = "NONE — no test catches it"
        else:
            verdict = ", ".join(f"`{t.split('::', 1)[-1]}`" for t in failing[:3]) + \
                      (f" (+{len(failing) - 3})" if len(failing) > 3 else "")
        print(f"| {kind} | {what} | `{path}` | {verdict} |  <!-- {time.perf_counter() - t0:.0f} s -->", flush=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
