"""Rig logs: what a lab rig records of a run, in a format it can write and flexsim can read —
the ground a calibration stands on.

A log is a table sampled at one uniform rate, one column per signal, each with its unit:

| column | unit | what |
|---|---|---|
| ``time`` | s | sample time, uniform, increasing (required) |
| ``tau1``, ``tau2`` | N·m | the joint torques commanded (required) |
| ``theta1``, ``theta2`` | rad | the joint angles as the encoders read them (required) |
| ``strain_root1``, ``strain_root2`` | 1 | the root strain gauges' readings (optional) |
| ``accel_tip1``, ``accel_tip2`` | m/s² | the tip accelerometers' readings (optional) |
| ``v_tip`` | m | link 2's tip deflection in its root frame (optional) |
| ``reference1``, ``reference2`` | rad | the reference the controller tracked (optional) |

On disk: **CSV** whose header names each column with its unit in brackets (``time [s]``,
``tau1 [N·m]``, …; ``#`` lines before it are comments, the first one flexsim's provenance as
JSON), numbers written with 17 significant digits (a log read back is the log written, to the
bit); or **Parquet** with the same column names and the units and provenance in the schema's
metadata. :func:`read_log` refuses a file in one line naming the column (and row) at fault: a
missing required column, an unknown one, a unit that is not the column's, a value that is not a
finite number, a time that does not increase uniformly.

:func:`log_from_run` turns a closed-loop run into the log a rig would have written of it (what
the encoders and gauges gave the controller, the torque commanded); ``flexsim run --log FILE``
writes one.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexsim.errors import SpecError

__all__ = ["COLUMNS", "REQUIRED", "RigLog", "read_log", "write_log", "log_from_run"]

#: Every column a log may hold: name → unit.
COLUMNS = {"time": "s", "tau1": "N·m", "tau2": "N·m", "theta1": "rad", "theta2": "rad",
           "strain_root1": "1", "strain_root2": "1", "accel_tip1": "m/s²", "accel_tip2": "m/s²", "v_tip": "m",
           "reference1": "rad", "reference2": "rad"}
#: What every log must hold.
REQUIRED = ("time", "tau1", "tau2", "theta1", "theta2")
_UNIT_ALIASES = {"N·m": {"N·m", "N m", "Nm", "N*m", "N.m"}, "m/s²": {"m/s²", "m/s^2", "m/s2"}, "1": {"1", "-", ""}}
_SUFFIXES = (".csv", ".parquet")
#: Sample times may deviate from uniform by this fraction of the period (a rig's clock jitter).
TIME_JITTER = 1e-6


@dataclass(frozen=True)
class RigLog:
    """One log: its columns (name → values, every one of the same length) and where it came from.

    Attributes
    ----------
    columns : dict of str to ndarray
        :data:`COLUMNS` names → values (each in its column's unit), ``time`` first.
    provenance : dict
        What made it (flexsim's version, the arm, the controller, the run's options); a rig's own
        log says what the lab wants said.
    """

    columns: dict
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        _check_columns(self.columns, "log")

    @property
    def time_s(self) -> np.ndarray:
        return self.columns["time"]

    @property
    def sample_period_s(self) -> float:
        t = self.time_s
        return float((t[-1] - t[0]) / (len(t) - 1))

    def __len__(self):
        return len(self.time_s)


def _check_columns(columns, where):
    names = list(columns)
    unknown = [n for n in names if n not in COLUMNS]
    if unknown:
        raise SpecError(f"{where}: unknown column {unknown[0]!r}; a log's columns are {', '.join(COLUMNS)}")
    missing = [n for n in REQUIRED if n not in columns]
    if missing:
        raise SpecError(f"{where}: no column {missing[0]!r} ({COLUMNS[missing[0]]}); every log holds "
                        f"{', '.join(REQUIRED)}")
    n = len(columns["time"])
    if n < 2:
        raise SpecError(f"{where}: {n} sample(s); a log needs two or more")
    for name, values in columns.items():
        v = np.asarray(values)
        if v.shape != (n,):
            raise SpecError(f"{where}: column {name!r} has {v.size} values for {n} times")
        bad = np.nonzero(~np.isfinite(v))[0]
        if bad.size:
            raise SpecError(f"{where}: column {name!r} row {int(bad[0]) + 1}: {float(v[bad[0]])!r} is not a finite number")
    t = np.asarray(columns["time"], float)
    dt = np.diff(t)
    if not np.all(dt > 0):
        row = int(np.nonzero(dt <= 0)[0][0]) + 2
        raise SpecError(f"{where}: column 'time' row {row}: {float(t[row - 1])!r} s does not increase")
    period = float(np.median(dt))                      # the rate most samples keep
    off = np.abs(dt - period) > TIME_JITTER * period + 1e-12
    if off.any():
        row = int(np.nonzero(off)[0][0]) + 2
        raise SpecError(f"{where}: column 'time' row {row}: a step of {dt[row - 2]:.6g} s where the log's period is "
                        f"{period:.6g} s; a log is sampled at one uniform rate (resample it)")


def _canonical_unit(column, unit, where):
    unit = unit.strip()
    want = COLUMNS[column]
    if unit == want or unit in _UNIT_ALIASES.get(want, ()):
        return want
    raise SpecError(f"{where}: column {column!r} is in {unit!r}; it must be in {want} (convert it, and name the "
                    f"unit in the header: '{column} [{want}]')")


def write_log(log: RigLog, path):
    """Write a log atomically (nothing half written).

    Parameters
    ----------
    log : RigLog
    path : str or Path
        ``.csv`` (units in the header, provenance in the first comment line) or ``.parquet``
        (units and provenance in the schema's metadata).

    Returns
    -------
    Path
        ``path``.
    """
    from flexsim.atomic import atomic_path

    path = Path(path)
    if path.suffix not in _SUFFIXES:
        raise SpecError(f"log {str(path)!r}: a log file ends in .csv or .parquet")
    names = [n for n in COLUMNS if n in log.columns]
    if path.suffix == ".csv":
        buf = io.StringIO()
        buf.write("# flexsim rig log: " + json.dumps(log.provenance, sort_keys=True, default=str) + "\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([f"{n} [{COLUMNS[n]}]" for n in names])
        data = np.column_stack([np.asarray(log.columns[n], float) for n in names])
        for row in data:
            w.writerow([repr(float(x)) for x in row])
        with atomic_path(path) as tmp:
            Path(tmp).write_text(buf.getvalue(), encoding="utf-8")
        return path
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({n: np.asarray(log.columns[n], float) for n in names})
    meta = {"flexsim.units": json.dumps({n: COLUMNS[n] for n in names}),
            "flexsim.provenance": json.dumps(log.provenance, sort_keys=True, default=str)}
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, str(tmp))
    return path


def read_log(path) -> RigLog:
    """Read a rig log.

    Parameters
    ----------
    path : str or Path
        A ``.csv`` or ``.parquet`` file in the format of :mod:`flexsim.io.logs`.

    Returns
    -------
    RigLog

    Raises
    ------
    SpecError
        In one line naming the column (and row) at fault: a missing required column, an unknown
        one, a unit that is not the column's, a value that is not a finite number, a time that
        does not increase at one rate.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from flexsim.io.logs import RigLog, read_log, write_log
    >>> t = np.arange(5) * 1e-3
    >>> log = RigLog({"time": t, "tau1": 0.1 * t, "tau2": 0 * t, "theta1": t ** 2, "theta2": 0 * t})
    >>> path = write_log(log, pathlib.Path(tempfile.mkdtemp()) / "log.csv")
    >>> np.array_equal(read_log(path).columns["theta1"], t ** 2)
    True
    """
    path = Path(path)
    where = f"log {str(path)!r}"
    if path.suffix not in _SUFFIXES:
        raise SpecError(f"{where}: a log file ends in .csv or .parquet")
    if not path.is_file():
        raise SpecError(f"{where}: no such file")
    if path.suffix == ".parquet":
        return _read_parquet(path, where)
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    provenance, body = {}, []
    for i, line in enumerate(lines):
        if line.startswith("#"):
            if line.startswith("# flexsim rig log: "):
                try:
                    provenance = json.loads(line[len("# flexsim rig log: "):])
                except json.JSONDecodeError:
                    provenance = {}
            continue
        body = lines[i:]
        break
    rows = list(csv.reader(body))
    if not rows:
        raise SpecError(f"{where}: no header; the first line after the comments names the columns, e.g. 'time [s], "
                        f"tau1 [N·m], …'")
    names = []
    for cell in rows[0]:
        cell = cell.strip()
        if "[" not in cell or not cell.endswith("]"):
            raise SpecError(f"{where}: header {cell!r} names no unit; write it as 'name [unit]', e.g. 'time [s]'")
        name, unit = cell[:-1].split("[", 1)
        name = name.strip()
        if name not in COLUMNS:
            raise SpecError(f"{where}: unknown column {name!r}; a log's columns are {', '.join(COLUMNS)}")
        if name in names:
            raise SpecError(f"{where}: column {name!r} twice")
        _canonical_unit(name, unit, where)
        names.append(name)
    data = {n: [] for n in names}
    for r, row in enumerate(rows[1:], start=1):
        if not row:
            continue
        if len(row) != len(names):
            raise SpecError(f"{where}: row {r} has {len(row)} values for {len(names)} columns")
        for n, cell in zip(names, row):
            try:
                data[n].append(float(cell))
            except ValueError:
                raise SpecError(f"{where}: column {n!r} row {r}: {cell!r} is not a number") from None
    columns = {n: np.array(v, float) for n, v in data.items()}
    _check_columns(columns, where)
    return RigLog(columns, provenance)


def _read_parquet(path, where):
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(str(path))
    except Exception as exc:                      # a corrupt or foreign file: one line
        raise SpecError(f"{where}: not a Parquet table ({type(exc).__name__}: {exc})") from None
    meta = table.schema.metadata or {}
    units = json.loads(meta.get(b"flexsim.units", b"{}"))
    provenance = json.loads(meta.get(b"flexsim.provenance", b"{}"))
    columns = {}
    for name in table.column_names:
        if name not in COLUMNS:
            raise SpecError(f"{where}: unknown column {name!r}; a log's columns are {', '.join(COLUMNS)}")
        if name not in units:
            raise SpecError(f"{where}: column {name!r} states no unit; give the schema metadata 'flexsim.units' "
                            f"(JSON: column → unit, e.g. {{\"{name}\": \"{COLUMNS[name]}\"}})")
        _canonical_unit(name, units[name], where)
        try:
            columns[name] = np.asarray(table.column(name).to_numpy(zero_copy_only=False), float)
        except (TypeError, ValueError):
            raise SpecError(f"{where}: column {name!r} does not hold numbers") from None
    _check_columns(columns, where)
    return RigLog(columns, provenance)


def log_from_run(result, spec=None, controller=None) -> RigLog:
    """The log a rig would have written of a closed-loop run.

    Parameters
    ----------
    result : RunResult
        A run of :func:`flexsim.sim.mujoco_loop.run_closed_loop` (or of a batch).
    spec : ArmSpec, optional
        The arm it ran on (its name goes into the provenance).
    controller : str, optional
        What ran it (a file or a reference), for the provenance.

    Returns
    -------
    RigLog
        The torques commanded, the joint angles as the encoders gave them to the controller (the
        true angles where the arm has no rig sensors), the gauges' and accelerometers' readings
        where the run had them, link 2's tip deflection and the reference.
    """
    sig = result.controller_signals
    t = np.asarray(result.time_s, float)
    cols = {"time": t, "tau1": result.torque[:, 0], "tau2": result.torque[:, 1]}
    for j in (1, 2):
        read = sig.get(f"encoders/theta{j}_read")
        cols[f"theta{j}"] = np.asarray(read[1] if read else result.theta[:, j - 1], float)
    for k in (1, 2):
        if f"strain_gauges/strain_root{k}_read" in sig:
            cols[f"strain_root{k}"] = np.asarray(sig[f"strain_gauges/strain_root{k}_read"][1], float)
        if f"accelerometers/accel_tip{k}_read" in sig:
            cols[f"accel_tip{k}"] = np.asarray(sig[f"accelerometers/accel_tip{k}_read"][1], float)
    cols["v_tip"] = np.asarray(result.v_tip, float)
    cols["reference1"], cols["reference2"] = result.reference[:, 0], result.reference[:, 1]
    from flexsim._version import __version__

    options = result.options
    provenance = {"made_by": f"flexsim {__version__} (a simulated run on MuJoCo)",
                  "arm_spec": getattr(spec, "name", None), "controller": controller,
                  "rate_hz": getattr(options, "rate_hz", None), "seed": getattr(options, "seed", None),
                  "noise_std_rad": getattr(options, "noise_std_rad", None),
                  "stable": bool(result.stable)}
    return RigLog(cols, provenance)
