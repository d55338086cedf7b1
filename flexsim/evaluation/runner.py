"""Run a scenario suite: one case in, one result row out (:func:`run_case`, nothing shared), rows
stored as they finish so an interrupted evaluation resumes where it stopped (:func:`evaluate`),
and a report over controllers and families (:func:`report_markdown`).

Serial and process-pool runs call the same :func:`run_case` on the same cases, whose seeds come
from the suite: the rows cannot differ with the number of workers.
"""

from __future__ import annotations

import functools
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..errors import FlexsimError, SimulationDiverged, SpecError
from ..strict_json import dumps
from .suite import Case, Suite

__all__ = ["run_case", "evaluate", "load_rows", "report_markdown", "SETTLE_TOL_RAD"]

#: A joint is settled when its error stays below this (0.01°).
SETTLE_TOL_RAD = 1.7e-4


@functools.lru_cache(maxsize=16)
def _arm(spec_path, payload_kg, e_factor, beta):
    from ..loop_analysis import arm_variant
    from ..mujoco_arm import MujocoArm
    from ..spec import load_arm_spec

    spec = load_arm_spec(spec_path)
    spec = arm_variant(spec, spec.payload_mass_kg if payload_kg is None else payload_kg, e_factor)
    if beta is not None:
        spec = spec.replace(stiffness_damping_s=beta)
    return spec, MujocoArm.from_spec(spec)


@functools.lru_cache(maxsize=8)
def _controller(path):
    from ..controller_files import load_controller

    return load_controller(path)


def _settle_time(t, err, after_s):
    """First time after ``after_s`` from which every joint error stays below the tolerance."""
    bad = np.nonzero(np.any(err >= SETTLE_TOL_RAD, axis=1) | (t < after_s))[0]
    if not bad.size:
        return float(t[0])
    return None if bad[-1] == len(t) - 1 else float(t[bad[-1] + 1])


def run_case(controller_path, case: Case, arm_spec_path) -> dict:
    """One case on the nonlinear MuJoCo arm (and its linear twin): a result row (strict JSON)."""
    from ..sim import Reference, RunOptions, TorqueDisturbance, run_closed_loop

    K, record = _controller(str(controller_path))
    spec, arm = _arm(str(arm_spec_path), case.payload_kg, case.e_factor, case.stiffness_damping_s)
    dist = TorqueDisturbance(case.disturbance[0], case.disturbance[1], tuple(case.disturbance[2:])) \
        if case.disturbance else None
    options = RunOptions(duration_s=case.duration_s, rate_hz=case.rate_hz, noise_std_rad=case.noise_std_rad,
                         seed=case.seed, torque_limit_nm=case.torque_limit_nm, disturbance=dist, shape_every=10**9)
    ref = Reference(tuple(case.start_rad), tuple(case.target_rad), case.profile, case.move_time_s)
    row = {"controller": record.get("name", Path(controller_path).stem), "case_id": case.case_id,
           "family": case.family, "error": None}
    t0 = time.perf_counter()
    try:
        r = run_closed_loop(spec, arm, K, ref, options)
    except SimulationDiverged as exc:
        r = exc.trace
        row["error"] = str(exc)
    except FlexsimError as exc:
        row.update(stable=False, success=False, error=str(exc), wall_s=time.perf_counter() - t0)
        return row
    err = np.abs(r.reference - r.theta)
    end = ref.end_time_s if dist is None else dist.start_s + dist.duration_s
    settle = _settle_time(r.time_s, err, end) if len(r.time_s) else None
    limit = case.torque_limit_nm
    peak = float(np.abs(r.torque).max()) if len(r.torque) else math.nan
    row.update(
        stable=bool(r.stable),
        within_limits=bool(limit is None or peak < 0.999 * limit),
        settled=settle is not None,
        settling_time_s=None if settle is None else settle - end,
        final_error_rad=float(err[-1].max()) if len(err) else None,
        residual_tip_m=float(np.abs(r.v_tip[r.time_s > end]).max()) if np.any(r.time_s > end) else None,
        peak_torque_nm=peak,
        energy_n2m2s=float(np.sum(r.torque**2) / case.rate_hz),
        linear_final_error_rad=(float(np.abs(r.reference[-1] - r.linear["theta"][-1]).max())
                                if r.linear else None),
        wall_s=time.perf_counter() - t0)
    row["success"] = bool(row["stable"] and row["within_limits"] and row["settled"])
    return row


def _row_path(out, controller_stem, case_id):
    return Path(out) / "rows" / controller_stem / f"{case_id}.json"


def evaluate(controllers, suite: Suite, out, workers=1, progress=None, scheduler=None):
    """Every case of ``suite`` for every controller; rows written as they finish, cases with a row
    already on disk skipped (resume). Returns the rows, in suite order.

    ``workers`` > 1 spreads cases over local processes (``concurrent.futures``); ``scheduler``
    (``tcp://HOST:PORT``, or a ``distributed.Client``) submits them to a running Dask cluster
    (``pip install -e ".[cluster]"``); a case lost with a worker is recomputed by Dask. The rows
    are the same whichever runs them: each case carries its own seed, and nothing is shared.
    """
    out = Path(out)
    todo, done = [], 0
    for c in controllers:
        for case in suite.cases:
            if _row_path(out, Path(c).stem, case.case_id).is_file():
                done += 1
            else:
                todo.append((str(c), case))
    total = done + len(todo)
    t0 = time.perf_counter()
    count = [done]

    def finished(c, case, row):
        write_text_atomic(_row_path(out, Path(c).stem, case.case_id), dumps(row, sort_keys=True) + "\n")
        count[0] += 1
        if progress:
            rate = (count[0] - done) / max(time.perf_counter() - t0, 1e-9)
            eta = (total - count[0]) / rate if rate > 0 else math.inf
            progress(count[0], total, rate, eta)

    if scheduler is not None:
        _on_dask(scheduler, todo, suite.arm_spec, finished)
    elif workers <= 1:
        for c, case in todo:
            finished(c, case, run_case(c, case, suite.arm_spec))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_case, c, case, suite.arm_spec): (c, case) for c, case in todo}
            for fut in as_completed(futures):
                c, case = futures[fut]
                finished(c, case, fut.result())
    rows = load_rows(controllers, suite, out)
    _write_parquet(rows, out / "results.parquet")
    return rows


def _on_dask(scheduler, todo, arm_spec, finished):
    """The same cases through Dask distributed: a thin adapter over :func:`run_case`."""
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise SpecError("--scheduler needs Dask distributed: pip install -e \".[cluster]\"") from None
    own = not hasattr(scheduler, "submit")
    try:
        client = Client(scheduler, timeout="10s") if own else scheduler
    except OSError as exc:
        raise SpecError(f"--scheduler {scheduler!r}: no Dask scheduler reachable ({exc})") from None
    try:
        # Controller and spec files must be readable by the workers (a shared filesystem or the
        # same checkout); pure=False: every case runs, even two that look alike.
        futures = {client.submit(run_case, c, case, str(arm_spec), pure=False, retries=2): (c, case)
                   for c, case in todo}
        for fut in dask_completed(futures):
            c, case = futures[fut]
            finished(c, case, fut.result())
    finally:
        if own:
            client.close()


def load_rows(controllers, suite, out):
    rows = []
    for c in controllers:
        for case in suite.cases:
            p = _row_path(out, Path(c).stem, case.case_id)
            if p.is_file():
                rows.append(json.loads(p.read_text()))
    return rows


def _write_parquet(rows, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..atomic import atomic_path

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pylist(rows), str(tmp))


def report_markdown(rows, suite: Suite) -> str:
    """Per controller and scenario family: success rate, settling (median, worst), final error,
    residual tip vibration, peak torque, control energy."""
    def f(x, spec=".3g"):
        return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)

    lines = [f"# Evaluation of suite {suite.name!r} ({len(suite.cases)} cases per controller)", "",
             "| controller | family | success | settling median (s) | settling worst (s) | final error worst (rad) "
             "| residual tip worst (mm) | peak torque (N·m) | energy median (N²·m²·s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["controller"], r["family"]) for r in rows}, key=lambda k: (k[0], k[1]))
    for ctrl, fam in [(c, None) for c in sorted({r["controller"] for r in rows})] + keys:
        sel = [r for r in rows if r["controller"] == ctrl and (fam is None or r["family"] == fam)]
        settle = [r["settling_time_s"] for r in sel if r.get("settling_time_s") is not None]
        unsettled = any(r.get("settling_time_s") is None for r in sel)
        fe = [r["final_error_rad"] for r in sel if r.get("final_error_rad") is not None]
        tip = [r["residual_tip_m"] for r in sel if r.get("residual_tip_m") is not None]
        pk = [r["peak_torque_nm"] for r in sel if r.get("peak_torque_nm") is not None]
        en = [r["energy_n2m2s"] for r in sel if r.get("energy_n2m2s") is not None]
        lines.append(
            f"| {ctrl} | {fam or '**all**'} | {sum(r['success'] for r in sel)}/{len(sel)} | "
            f"{f(statistics.median(settle)) if settle else '—'} | "
            f"{'not settled' if unsettled else f(max(settle)) if settle else '—'} | {f(max(fe)) if fe else '—'} | "
            f"{f(1e3 * max(tip)) if tip else '—'} | {f(max(pk)) if pk else '—'} | "
            f"{f(statistics.median(en)) if en else '—'} |")
    return "\n".join(lines) + "\n"


def print_progress(done, total, rate, eta):
    print(f"\r  {done}/{total} cases, {rate * 3600:.0f} cases/h, ETA {eta:.0f} s", end="", file=sys.stderr,
          flush=True)
    if done == total:
        print(file=sys.stderr)


def _check_controllers(paths):
    for p in paths:
        if not Path(p).is_file():
            raise SpecError(f"--controllers: {p!r} not found")
