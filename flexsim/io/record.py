"""rerun recordings (rerun-sdk 0.41, pinned): whole runs sent through the columnar API.

A recording is written headless to a temporary file beside the target and renamed when complete,
so a crash never leaves a half-written ``.rrd``. Logging happens after the physics, from
finished time-first arrays.
"""

from __future__ import annotations

import contextlib
import shutil
from typing import NamedTuple
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flexsim.atomic import atomic_path

__all__ = ["write_recording", "send_scalars", "send_shapes", "to_view_xy", "arm_view", "read_recording", "read_signals", "Signal",
           "blueprint_names", "view", "rrb", "PANELS", "COLORS"]

#: Colours per model/role, RGB 0–255.
COLORS = {
    "mujoco": (31, 119, 180),
    "fem": (255, 127, 14),
    "reference": (120, 120, 120),
    "rigid": (200, 200, 200),
    "tau1": (44, 160, 44),
    "tau2": (214, 39, 40),
    "tau1_linear": (152, 223, 138),
    "tau2_linear": (255, 152, 150),
}

#: The time-series panels: entity under /signals → title with its unit. v_tip is recorded in mm
#: (its range, tenths of a millimetre, would leave a metre axis with one tick).
PANELS = {"theta1": "θ1, shoulder (rad)", "theta2": "θ2, elbow (rad)", "v_tip": "tip deflection v_tip (mm)",
          "torque": "joint torques (N·m)"}


def _panels():
    return [rrb.TimeSeriesView(origin=f"/signals/{s}", name=title) for s, title in PANELS.items()]


@contextlib.contextmanager
def write_recording(path, application_id, blueprint=None):
    """Yield a :class:`rerun.RecordingStream` saving to ``path``; the file appears complete or not
    at all."""
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id)
        rec.save(str(tmp), default_blueprint=blueprint)
        try:
            yield rec
        finally:
            rec.flush()
            rec.disconnect()


def _time(time_s):
    return [rr.TimeColumn("time", duration=np.asarray(time_s, dtype=float))]


def send_scalars(rec, entity, time_s, values, names=None, colors=None, width=1.5):
    """One time series per column of ``values`` (samples, channels) under ``entity``."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    rec.send_columns(entity, indexes=_time(time_s), columns=rr.Scalars.columns(scalars=values))
    style = {"widths": [width] * values.shape[1]}
    if names is not None:
        style["names"] = list(names)
    if colors is not None:
        style["colors"] = [list(c) for c in colors]
    rec.log(entity, rr.SeriesLines(**style), static=True)


def to_view_xy(xy):
    """World (x, y), y up, to rerun's 2D view coordinates, y down: the arm is drawn the right way up."""
    out = np.array(xy, dtype=np.float32)
    out[..., 1] *= -1.0
    return out


def send_shapes(rec, entity, time_s, strips, color, radius=0.002, draw_order=0.0):
    """Line strips per frame: ``strips`` has shape (samples, nstrips, npoints, 2), world
    coordinates (y up); drawn in rerun's 2D view (y down) by :func:`to_view_xy`. A higher
    ``draw_order`` is drawn on top."""
    strips = to_view_xy(strips)
    k, s = strips.shape[:2]
    cols = rr.LineStrips2D.columns(strips=strips.reshape(k * s, *strips.shape[2:])).partition([s] * k)
    rec.send_columns(entity, indexes=_time(time_s), columns=cols)
    rec.log(entity, rr.LineStrips2D.from_fields(colors=[list(color)], radii=[radius], draw_order=draw_order),
            static=True)


def arm_view(origin, name, reach_m):
    """A 2D view of the arm framed on its whole workspace (a disc of radius ``reach_m``)."""
    r = 1.08 * float(reach_m)
    return rrb.Spatial2DView(origin=origin, name=name,
                             visual_bounds=rrb.VisualBounds2D(x_range=[-r, r], y_range=[-r, r]))


def read_recording(path):
    """Temporal row counts and component names per entity of a ``.rrd`` (for checks and tests).

    Returns
    -------
    dict
        entity path -> {"rows": int, "components": set of str}; ``"__blueprints__"`` -> count.
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    out = {}
    for chunk in reader.stream().to_chunks():
        if chunk.is_static:
            continue
        entry = out.setdefault(chunk.entity_path, {"rows": 0, "components": set()})
        entry["rows"] += chunk.num_rows
        entry["components"] |= {n for n in chunk.to_record_batch().schema.names
                                if ":" in n}
    out["__blueprints__"] = len(reader.blueprints())
    return out


class Signal(NamedTuple):
    """One recorded time series: sample times (s, ascending), values (one column per series),
    the unit, and the series' names as the viewer shows them."""

    time_s: np.ndarray
    values: np.ndarray
    unit: str | None
    names: tuple


def read_signals(path) -> dict:
    """Every time series of a flexsim ``.rrd`` as numpy arrays, to read a run back from Python.

    Parameters
    ----------
    path : str or Path
        A recording written by ``flexsim run``, ``demo``, ``evaluate`` (its worst cases) or
        :func:`record_run`.

    Returns
    -------
    dict
        entity path (``"/signals/theta1/mujoco"``, ``"/signals/torque/mujoco"``,
        ``"/controller/strain_gauges/strain_root1_read"``, …) → :class:`Signal`: the sample
        times (s), the values (one column per series: the torque's two joints), the unit
        (``"rad"``, ``"mm"`` — v_tip is recorded in mm —, ``"N·m"``, ``"1"`` for a strain; ``None``
        where the recording states none) and the series' names.

    Raises
    ------
    SpecError
        The file is missing or not a recording.

    Examples
    --------
    >>> from flexsim.io.record import read_signals
    >>> signals = read_signals("runs/demo.rrd")                      # doctest: +SKIP
    >>> t, theta1, unit, _ = signals["/signals/theta1/mujoco"]      # doctest: +SKIP
    >>> float(theta1[-1, 0]), unit                                   # doctest: +SKIP
    (1.5707..., 'rad')
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    from flexsim.errors import SpecError

    if not Path(path).is_file():
        raise SpecError(f"recording {str(path)!r}: no such file")
    try:
        chunks = list(RrdReader(str(path)).stream().to_chunks())
    except Exception as exc:                        # rerun's own error type differs by release
        raise SpecError(f"recording {str(path)!r}: not a rerun recording ({exc})") from None
    parts, names = {}, {}
    for chunk in chunks:
        batch = chunk.to_record_batch()
        columns = batch.schema.names
        if chunk.is_static:
            if "SeriesLines:names" in columns:
                names[chunk.entity_path] = tuple(batch.column("SeriesLines:names").to_pylist()[-1] or ())
            continue
        if "time" not in columns or "Scalars:scalars" not in columns:
            continue
        t = np.asarray(batch.column("time").cast(pa.int64()), float) * 1e-9        # ns durations
        v = np.asarray(batch.column("Scalars:scalars").to_pylist(), float)
        parts.setdefault(chunk.entity_path, []).append((t, v.reshape(len(t), -1)))
    out = {}
    for entity, pieces in parts.items():
        t = np.concatenate([a for a, _ in pieces])
        v = np.concatenate([b for _, b in pieces])
        order = np.argsort(t, kind="stable")
        series = names.get(entity, ())
        out[entity] = Signal(t[order], v[order], _unit_of(entity, series), series)
    return out


def _unit_of(entity, series):
    """A series' unit: the one its name states ("theta1_read (rad)"), else its panel's."""
    for text in (*series, PANELS.get(entity.split("/")[2], "") if entity.startswith("/signals/") else ""):
        if text.endswith(")") and "(" in text:
            return text[text.rindex("(") + 1:-1]
    return None


def blueprint_names(path):
    """The view titles of a ``.rrd``'s blueprint (what the viewer's panels are called)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    names = set()

    def walk(x):
        if isinstance(x, str):
            names.add(x)
        elif isinstance(x, (list, tuple)):
            for y in x:
                walk(y)
        elif isinstance(x, dict):
            for y in x.values():
                walk(y)
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            for col in chunk.to_record_batch().columns:
                try:
                    walk(col.to_pylist())
                except Exception:           # binary columns: not text
                    pass
    return names


def view(path):
    """Open a recording in the rerun viewer; returns the viewer's exit status.

    Raises
    ------
    SpecError
        When the file is missing, or this machine has no display (the message says how to open
        it elsewhere, or in a browser).
    """
    import os
    import subprocess
    import sys

    from flexsim.errors import SpecError

    if not os.path.isfile(path):
        raise SpecError(f"recording {str(path)!r} not found")
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SpecError(f"no display on this machine; on a desktop run: rerun {path} (or here: rerun {path} "
                        f"--serve-web, then open the address it prints)")
    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    return subprocess.call(cmd)


def magnify_deflection(shape_xy, scale):
    """Exaggerate each link's deflection in its own root frame, for display.

    ``shape_xy`` is (samples, 2, npoints, 2), each link's points from root to tip with its first
    two points on the root tangent. Link 2's root moves with link 1's magnified tip.
    """
    s = np.array(shape_xy, dtype=float)
    out = np.empty_like(s)
    offset = np.zeros(s.shape[:1] + (2,))
    for k in range(s.shape[1]):
        root = s[:, k, :1, :]
        u = s[:, k, 1, :] - s[:, k, 0, :]
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        n = np.stack([-u[:, 1], u[:, 0]], axis=-1)
        rel = s[:, k] - root
        along = np.einsum("kpi,ki->kp", rel, u)
        across = np.einsum("kpi,ki->kp", rel, n)
        out[:, k] = root + offset[:, None, :] + along[..., None] * u[:, None] + scale * across[..., None] * n[:, None]
        offset = out[:, k, -1] - s[:, k, -1]
    return out


def _reach(shapes):
    """Largest distance from the shoulder of any point of a (samples, …, 2) shape array (m)."""
    if shapes is None or not np.size(shapes):
        return 0.6
    return float(np.nanmax(np.linalg.norm(np.asarray(shapes, float), axis=-1)))


def record_comparison(response, path, magnify=50.0):
    """A ``.rrd`` of one FEM-vs-MuJoCo pulse: traces overlaid, both arms' shapes over time (true
    and with deflection magnified)."""
    r = response
    t = r.time_s
    fem, mj = COLORS["fem"], COLORS["mujoco"]
    bp = rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(*_panels()),
        rrb.Vertical(arm_view("/arm", "arm (true scale)", _reach(r.shape_fem)),
                     arm_view("/arm_magnified", f"arm, deflection x{magnify:g}", _reach(r.shape_fem))),
        column_shares=[1, 1]), collapse_panels=True)
    with write_recording(path, "flexsim-compare", bp) as rec:
        for i, name in enumerate(("theta1", "theta2")):
            send_scalars(rec, f"signals/{name}/fem", t, r.theta_fem[:, i], ["FEM"], [fem])
            send_scalars(rec, f"signals/{name}/mujoco", t, r.theta_mujoco[:, i], ["MuJoCo"], [mj])
        send_scalars(rec, "signals/v_tip/fem", t, 1e3 * np.asarray(r.v_tip_fem), ["FEM"], [fem])
        send_scalars(rec, "signals/v_tip/mujoco", t, 1e3 * np.asarray(r.v_tip_mujoco), ["MuJoCo"], [mj])
        send_scalars(rec, "signals/torque", t, r.torque, ["tau1", "tau2"], [COLORS["tau1"], COLORS["tau2"]])
        if r.shape_fem is not None:
            send_shapes(rec, "arm/fem", t, r.shape_fem, fem, 0.003, draw_order=1.0)
            send_shapes(rec, "arm/mujoco", t, r.shape_mujoco, mj, 0.0015, draw_order=2.0)
            send_shapes(rec, "arm_magnified/fem", t, magnify_deflection(r.shape_fem, magnify), fem, 0.003, 1.0)
            send_shapes(rec, "arm_magnified/mujoco", t, magnify_deflection(r.shape_mujoco, magnify), mj, 0.0015, 2.0)
    return path


def _units(result, group):
    return ", ".join(sorted({u.split(" ")[0] for n, (u, _) in result.controller_signals.items()
                             if n.split("/")[0] == group}))


def record_run(result, path, title="flexsim run", magnify=20.0):
    """A ``.rrd`` of one closed-loop run: reference, MuJoCo and linear-twin traces per joint, tip
    deflection, torques, and the arm's shape per frame over the rigid arm (faint)."""
    r = result
    t = r.time_s
    mj, lin, ref = COLORS["mujoco"], COLORS["fem"], COLORS["reference"]
    # A law's own signals (a scheduled controller's scheduling variable and weights): one more panel.
    groups = sorted({name.split("/")[0] for name in r.controller_signals})
    extra = [rrb.TimeSeriesView(origin=f"/controller/{g}", name=f"controller: {g} ({_units(r, g)})") for g in groups]
    bp = rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(*_panels(), *extra),
        rrb.Vertical(arm_view("/arm", "arm (true scale)", _reach(r.rigid_xy)),
                     arm_view("/arm_magnified", f"arm, deflection x{magnify:g}", _reach(r.rigid_xy))),
        column_shares=[1, 1]), collapse_panels=True)
    with write_recording(path, title.replace(" ", "-"), bp) as rec:
        for i, name in enumerate(("theta1", "theta2")):
            send_scalars(rec, f"signals/{name}/reference", t, r.reference[:, i], ["reference"], [ref])
            send_scalars(rec, f"signals/{name}/mujoco", t, r.theta[:, i], ["MuJoCo"], [mj])
            if r.linear:
                send_scalars(rec, f"signals/{name}/linear", t, r.linear["theta"][:, i], ["linear FEM"], [lin])
        send_scalars(rec, "signals/v_tip/mujoco", t, 1e3 * np.asarray(r.v_tip), ["MuJoCo"], [mj])
        send_scalars(rec, "signals/torque/mujoco", t, r.torque, ["tau1", "tau2"], [COLORS["tau1"], COLORS["tau2"]])
        if r.linear:
            send_scalars(rec, "signals/v_tip/linear", t, 1e3 * np.asarray(r.linear["v_tip"]), ["linear FEM"], [lin])
            send_scalars(rec, "signals/torque/linear", t, r.linear["torque"], ["tau1 linear", "tau2 linear"],
                         [COLORS["tau1_linear"], COLORS["tau2_linear"]], width=0.8)
        for name, (unit, values) in sorted(r.controller_signals.items()):
            send_scalars(rec, f"controller/{name}", t[:len(values)], np.asarray(values, float),
                         [f"{name.split('/', 1)[-1]} ({unit.split(' ')[0]})"])
        if len(r.shape_time_s):
            # The rigid arm is faint and wide, underneath; the MuJoCo arm on top of it.
            send_shapes(rec, "arm/rigid", r.shape_time_s, r.rigid_xy, COLORS["rigid"], 0.004, draw_order=1.0)
            send_shapes(rec, "arm/mujoco", r.shape_time_s, r.shape_xy, mj, 0.002, draw_order=2.0)
            send_shapes(rec, "arm_magnified/rigid", r.shape_time_s, r.rigid_xy, COLORS["rigid"], 0.004, draw_order=1.0)
            send_shapes(rec, "arm_magnified/mujoco", r.shape_time_s, magnify_deflection(r.shape_xy, magnify), mj,
                        0.002, draw_order=2.0)
    return path
