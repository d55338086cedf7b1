"""Run a scenario suite: cases in, result rows out (:func:`case_rows`, nothing shared between
calls), rows stored as they finish so an interrupted evaluation resumes where it stopped
(:func:`evaluate`).

Cases run in lock-step batches (:mod:`flexsim.sim.lockstep`): one controller update for all the arms
of a batch, one ``mujoco.rollout`` per sample. Batches go to local processes (``workers``) or to a
Dask cluster (``scheduler``); a case's numbers do not depend on its batch, its process or its
machine (each case carries its own seed), so the rows are the same whichever runs them.

``fast=True`` runs MuJoCo's ``discrete`` integrator at :data:`FAST_TIMESTEP_S` instead of the
accurate explicit-spring step: many times cheaper, but it adds numerical damping ζ ≈ hω/2 to every
mode, so it is for closed-loop statistics only (never free vibration or ``compare``), and
:func:`fast_path_error` measures what it costs on the cases at hand.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from flexsim.atomic import write_text_atomic
from flexsim.io.controller_files import controller_id
from flexsim.errors import EvaluationError, EvaluationInterrupted, FlexsimError, SpecError
from flexsim.strict_json import dumps
from flexsim.evaluation.output_lock import output_lock
from flexsim.evaluation.suite import Case, Suite

__all__ = ["case_row", "case_rows", "evaluate",
           "SETTLE_TOL_RAD", "DEFAULT_BATCH"]

#: Version of what a row means; part of every row's key, so a resumed evaluation never mixes rows
#: of two meanings. 2: under a torque budget success means stable and settled with the torque
#: clipped at the budget (``time_at_limit_s`` says how long), not "never touched the budget". 4: a row
#: says when its (shaped) reference ends and what shaping added, and whether a feedforward ran. 5: the
#: settling time is ``settling_after_move_s`` (0.01° band, from the reference's end), apart from
#: ``flexsim run``'s ``settling_time_2pct_s`` (2 % band, from t = 0).
ROW_VERSION = 5

from flexsim.evaluation.cases import _controller, case_run  # noqa: E402
from flexsim.evaluation.rows import SETTLE_TOL_RAD, CaseRow, _row_values  # noqa: E402

#: Cases per lock-step batch (a batch is also the unit of work sent to a process or a Dask worker).
DEFAULT_BATCH = 16


def case_rows(items, arm_spec_path, fast=False, nthread=1) -> list:
    """Cases ``items`` = [(controller path, :class:`Case`), …] in one lock-step batch on the
    nonlinear MuJoCo arm (and its linear twin): a result row (strict JSON) for each, in order."""
    from flexsim.sim.mujoco_loop import run_closed_loops

    t0 = time.perf_counter()
    rows, runs, where = [None] * len(items), [], []
    for i, (c, case) in enumerate(items):
        rows[i] = {"controller": controller_id(c), "controller_name": _controller(str(c))[1].get("name", controller_id(c)),
                   "controller_file": str(c), "case_id": case.case_id, "family": case.family, "fast": bool(fast)}
        try:
            runs.append(case_run(c, case, arm_spec_path, fast))
            where.append(i)
        except FlexsimError as exc:
            rows[i].update(stable=False, success=False, error=str(exc))
    results = run_closed_loops(runs, linear_twin=True, nthread=nthread) if runs else []
    for i, r in zip(where, results):
        rows[i].update(_row_values(items[i][1], r))
    wall = (time.perf_counter() - t0) / max(len(items), 1)
    return [CaseRow(**row, wall_s=wall).to_dict() for row in rows]


def case_row(controller_path, case: Case, arm_spec_path, fast=False) -> dict:
    """One case alone (a batch of one): its result row."""
    return case_rows([(controller_path, case)], arm_spec_path, fast)[0]


def _row_path(out, controller_stem, case_id, key):
    """Where a row lives: under the key of everything that made it (:func:`case_key`), so two
    evaluations into one directory share only rows that are truly the same."""
    return Path(out) / "rows" / controller_stem / f"{case_id}-{key}.json"


def _file_digest(path):
    """A file's content hash; for a controller object (``module:object``), its matrices'. Cached
    per (path, size, modification time): a file edited in place is hashed again."""
    from flexsim.io.controller_files import is_reference

    if is_reference(path):
        return _digest(path, None, None)
    st = os.stat(path)
    return _digest(str(path), st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=128)
def _digest(path, size, mtime_ns):
    import hashlib

    from flexsim.io.controller_files import is_reference

    if is_reference(path):
        K, record = _controller(path)
        if not hasattr(K, "A"):                          # a control law: its own fingerprint
            return hashlib.sha256((K.digest() + json.dumps(record, sort_keys=True)).encode()).hexdigest()[:16]
        data = b"".join(np.ascontiguousarray(M, float).tobytes() for M in (K.A, K.B, K.C, K.D))
        return hashlib.sha256(data + json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _spec_digest(path):
    """The arm spec's content as loaded: an overlay and every file it stands on (``base``), so an
    edit to a base invalidates the rows of the arms built on it."""
    from flexsim.model.spec import arm_spec_as_dict, load_arm_spec

    return arm_spec_as_dict(load_arm_spec(path))


def case_key(controller_path, case: Case, arm_spec_path, fast=False):
    """What a stored row was computed from: the case as the suite defines it, the controller
    file's and the arm spec's contents, and the path (fast or accurate). A row whose key differs
    (the suite, the controller or the spec was edited) is recomputed on resume, never reused."""
    import hashlib

    text = json.dumps([case.to_dict(), _file_digest(str(controller_path)), _spec_digest(arm_spec_path),
                       bool(fast), ROW_VERSION], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _stored_row(out, controller_path, case, key):
    p = _row_path(out, controller_id(controller_path), case.case_id, key)
    if not p.is_file():
        return None
    try:
        row = CaseRow.from_dict(json.loads(p.read_text())).to_dict()
    except (ValueError, TypeError):                     # not ours, damaged or of another version: computed again
        return None
    return row if row["case_key"] == key else None


def _describe(m):
    return f"suite {m.get('suite')!r}, {'fast' if m.get('fast') else 'accurate'} path"


def _check_manifest(out, suite, fast):
    """An output directory holds one suite on one path: resuming must not mix fast and accurate rows."""
    path = out / "evaluation.json"
    mine = {"suite": suite.name, "fast": bool(fast), "arm_spec": suite.arm_spec.name}
    if path.is_file():
        try:
            theirs = json.loads(path.read_text())
        except ValueError:
            theirs = {}
        if (theirs.get("suite"), theirs.get("fast"), theirs.get("arm_spec")) != (mine["suite"], mine["fast"],
                                                                                 mine["arm_spec"]):
            raise SpecError(f"output directory {str(out)!r} holds rows of {_describe(theirs)}; this evaluation is "
                            f"{_describe(mine)}: use another output directory, or delete that one")
    else:
        write_text_atomic(path, dumps(mine, sort_keys=True) + "\n")


def _chunks(todo, size):
    return [todo[i:i + size] for i in range(0, len(todo), size)]


def _batch_size(ncases, batch, workers):
    """Batches of at most ``batch``, and enough of them (4 per worker) to keep every worker busy
    to the end."""
    return max(1, min(batch, math.ceil(ncases / (4 * workers))))


def evaluate(controllers, suite: Suite, out, workers=1, progress=None, scheduler=None, fast=False,
             batch=DEFAULT_BATCH):
    """Every case of ``suite`` for every controller; rows written as their batch finishes, cases
    with a row already on disk skipped (resume). Returns the rows, in suite order.

    Cases run in lock-step batches of up to ``batch`` (``batch=1``: one case at a time).
    ``workers`` > 1 spreads the batches over local processes (``concurrent.futures``);
    ``scheduler`` (``tcp://HOST:PORT``, or a ``distributed.Client``) submits them to a running Dask
    cluster (``pip install -e ".[cluster]"``); a batch lost with a worker is recomputed by Dask.
    The rows are the same whichever runs them.

    Parameters
    ----------
    controllers : list of str or Path
        Controller files (``.npz``).
    suite : Suite
        From :func:`flexsim.evaluation.load_suite`.
    out : str or Path
        Directory of the rows (``out/rows/CONTROLLER/CASE-KEY.json``, KEY the hash of everything that
        made the row: :func:`case_key`) and the manifest.
    workers : int
        Local processes.
    progress : callable, optional
        Called with (cases done, cases, cases per second, ETA in s).
    scheduler : str or distributed.Client, optional
    fast : bool
        MuJoCo's discrete integrator with a 10× timestep (checked against the accurate path by
        the CLI).
    batch : int
        Cases per lock-step batch.

    Returns
    -------
    list of dict

    Raises
    ------
    SpecError
        When another evaluation is writing into ``out`` now (:func:`~flexsim.evaluation.output_lock.output_lock`),
        or ``out`` holds rows of another suite or path.
    """
    out = Path(out)
    _check_controllers([str(c) for c in controllers])
    check_sample_rates(suite)
    with output_lock(out):
        return _evaluate(controllers, suite, out, workers, progress, scheduler, fast, batch)


def check_sample_rates(suite: Suite):
    """Refuse a suite whose sample rate cannot see the vibration it measures: every case's rate
    must be above twice the arm's first flexible mode (Nyquist; the FEM at the spec's own
    configuration). Below it the tip's peak and residual, read at the samples, alias to nonsense
    (at 3 Hz two samples of a 0.5 s run read a tip peak of 0 and a "stable" arm)."""
    from flexsim.model.fem import arm_fem
    from flexsim.model.spec import load_arm_spec

    slow = min(suite.cases, key=lambda c: c.rate_hz, default=None)
    if slow is None:
        return
    f1 = float(arm_fem(load_arm_spec(suite.arm_spec)).modes.frequencies_hz[0])
    if slow.rate_hz <= 2.0 * f1:
        raise SpecError(f"suite {suite.name!r}: case {slow.case_id} samples at {slow.rate_hz:g} Hz, not above twice "
                        f"the arm's first flexible mode ({f1:.3g} Hz, {suite.arm_spec.name} at its own "
                        f"configuration): its samples cannot see the vibration the rows measure; give rate_hz "
                        f"> {2 * f1:.4g}")


def _evaluate(controllers, suite, out, workers, progress, scheduler, fast, batch):
    _check_manifest(out, suite, fast)
    todo, done, keys = [], 0, {}
    for c in controllers:
        for case in suite.cases:
            keys[(str(c), case.case_id)] = key = case_key(c, case, suite.arm_spec, fast)
            if _stored_row(out, c, case, key) is not None:
                done += 1
            else:
                todo.append((str(c), case))
    total = done + len(todo)
    t0 = time.perf_counter()
    count = [done]
    if progress and todo:
        progress(done, total, 0.0, math.inf)            # at once: the first batch takes seconds

    def finished(items, rows):
        for (c, case), row in zip(items, rows):
            row["case_key"] = keys[(c, case.case_id)]
            write_text_atomic(_row_path(out, controller_id(c), case.case_id, row["case_key"]),
                              dumps(row, sort_keys=True) + "\n")
            count[0] += 1                        # per row, for the progress line
        if progress:
            rate = (count[0] - done) / max(time.perf_counter() - t0, 1e-9)
            eta = (total - count[0]) / rate if rate > 0 else math.inf
            progress(count[0], total, rate, eta)

    try:
        _run_all(todo, suite, finished, workers, scheduler, fast, batch)
    except KeyboardInterrupt:
        # Counted from what is stored: an interrupt between a row's rename and its count would
        # otherwise say one row fewer than the folder keeps.
        kept = sum(_stored_row(out, c, case, keys[(str(c), case.case_id)]) is not None
                   for c in controllers for case in suite.cases)
        raise EvaluationInterrupted(kept, total, out) from None
    rows, missing = [], []
    for c in controllers:
        for case in suite.cases:
            row = _stored_row(out, c, case, keys[(str(c), case.case_id)])
            (rows.append(row) if row is not None else missing.append(f"{controller_id(c)}/{case.case_id}"))
    if missing:
        raise EvaluationError(f"{len(missing)} of {len(keys)} rows expected in {str(out)!r} are not there after the "
                              f"evaluation (first: {', '.join(missing[:5])}): a writer removed or replaced them; "
                              f"evaluate again to compute them")
    _write_parquet(rows, out / "results.parquet")
    return rows


def _run_all(todo, suite, finished, workers, scheduler, fast, batch):
    """Every batch of ``todo``, in this process, over local processes or on Dask; ``finished``
    stores each batch's rows as it comes back."""
    if scheduler is not None:
        _on_dask(scheduler, todo, suite.arm_spec, finished, fast, batch)
    elif workers <= 1:
        for items in _chunks(todo, max(1, batch)):
            finished(items, case_rows(items, suite.arm_spec, fast))
    else:
        size = _batch_size(len(todo), batch, workers)
        # Processes fork from this one and share its BLAS setting (one thread, set by the CLI).
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
        try:
            futures = {pool.submit(case_rows, items, suite.arm_spec, fast): items for items in _chunks(todo, size)}
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
        except BaseException:
            # Ctrl-C, SIGTERM or an error: the workers are killed now, not waited for (their batches
            # are lost; every row already written stays, and a resume computes the rest).
            _kill_pool(pool)
            raise
        pool.shutdown()


def _worker_init():
    """A pool worker: dies with its parent (Linux ``PR_SET_PDEATHSIG``: no orphan computes on after
    the evaluation is killed), and leaves Ctrl-C to the parent, which stops it."""
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)     # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):                                  # not Linux: no such call
        pass
    if os.getppid() == 1:                                              # the parent died already
        os._exit(1)


def _kill_pool(pool):
    """Kill the workers and drop the pool without waiting. Its manager thread, seeing the workers
    die, may close the pool's wake-up pipe before ``shutdown`` writes to it (``OSError: [Errno 9]
    Bad file descriptor``, seen once in a Ctrl-C test): that, or a worker already gone, must not
    replace the interrupt being handled."""
    import contextlib

    for p in list(getattr(pool, "_processes", {}).values()):
        with contextlib.suppress(OSError):
            p.kill()
    with contextlib.suppress(OSError):
        pool.shutdown(wait=False, cancel_futures=True)


def _check_scheduler_address(address):
    """``tcp://HOST:PORT`` (or ``HOST:PORT``), PORT a number: else one line, before any connection."""
    import re

    m = re.fullmatch(r"(?:(tcp|tls|inproc|ws|wss)://)?([^:/\s]+):(\d{1,5})", str(address).strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise SpecError(f"Dask scheduler address {address!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786")


def _on_dask(scheduler, todo, arm_spec, finished, fast, batch):
    """The same batches through Dask distributed: a thin adapter over :func:`case_rows`."""
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError:
        raise SpecError("a Dask scheduler needs Dask distributed: pip install -e \".[cluster]\"") from None
    own = not hasattr(scheduler, "submit")
    if own:
        _check_scheduler_address(scheduler)
    try:
        client = Client(scheduler, timeout="10s") if own else scheduler
    except (OSError, ValueError, TypeError) as exc:
        raise SpecError(f"Dask scheduler {scheduler!r}: not reachable ({exc})") from None
    try:
        size = _batch_size(len(todo), batch, max(1, sum(client.nthreads().values())))
        # Controller and spec files must be readable by the workers (a shared filesystem or the
        # same checkout); pure=False: every batch runs, even two that look alike.
        futures = {client.submit(case_rows, items, str(arm_spec), fast, pure=False, retries=2): items
                   for items in _chunks(todo, size)}
        for fut in dask_completed(futures):
            finished(futures[fut], fut.result())
    finally:
        if own:
            client.close()


def _write_parquet(rows, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from flexsim.atomic import atomic_path

    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_pylist(rows), str(tmp))


def _check_controllers(paths):
    """Every controller exists (an object: importable) and has its own name: rows, the table and
    the report are keyed by it (a file's stem, an object's name)."""
    from flexsim.io.controller_files import is_reference, read_controller

    for p in paths:
        if is_reference(p):
            read_controller(p)                      # importable, a state space: else one line now
        elif not Path(p).is_file():
            raise SpecError(f"controller {p!r} not found")
    names = [controller_id(p) for p in paths]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SpecError(f"controllers {', '.join(map(repr, twice))}: two controllers share a name (a file's stem, an "
                        f"object's name), which keys their rows; rename a copy")


def record_worst_cases(controllers, rows, suite: Suite, out_dir, fast=False, failed=None):
    """Re-run each controller's worst case (:func:`~flexsim.evaluation.report.worst_case`) alone
    with shapes and write ``worst-<stem>.rrd``; returns {controller stem: (case id, path)}. The
    runner owns every physics run; the report only reads rows.

    A recording that cannot be made (its case refused again, a full disk) is not a lost
    evaluation: ``failed`` (a dict, if given) gets {controller stem: (case id, why)}, and the
    others are still recorded."""
    import dataclasses

    from flexsim.errors import FlexsimError
    from flexsim.sim.mujoco_loop import run_closed_loops
    from flexsim.io.record import record_run
    from flexsim.evaluation.report import worst_case

    written = {}
    cases = {c.case_id: c for c in suite.cases}
    for c in controllers:
        name = controller_id(c)                          # a controller is its file, unique per evaluation
        w = worst_case(rows, name)
        if w is None or w["case_id"] not in cases:
            continue
        path = Path(out_dir) / f"worst-{name}.rrd"
        try:
            run = case_run(c, cases[w["case_id"]], suite.arm_spec, fast)
            run = dataclasses.replace(run, options=dataclasses.replace(run.options, shape_every=5))
            result = run_closed_loops([run])[0]
            record_run(result, path, title=f"flexsim evaluate worst {name} {w['case_id']}")
        except (FlexsimError, OSError) as exc:
            if failed is not None:
                failed[name] = (w["case_id"], str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            continue
        written[name] = (w["case_id"], str(path))
    return written
