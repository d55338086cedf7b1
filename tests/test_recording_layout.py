"""Recordings a person can read: every time-series panel titled with its unit, the tip deflection
in millimetres (so its axis has ticks), distinct colours for every overlaid channel, and the same
layout in every recording flexsim writes."""

import types

import numpy as np

from flexsim.cli import main
from flexsim.io.record import COLORS, PANELS, blueprint_names, record_comparison


def _units(names):
    return {n for n in names if n.endswith(")") and "(" in n}


def test_run_recording_panels_units_and_colours(tmp_path):
    out = tmp_path / "r.rrd"
    assert main(["run", "--controller", "controllers/recommended.npz", "--duration", "0.3", "--out", str(out)]) == 0
    names = blueprint_names(out)
    assert {"θ1, shoulder (rad)", "θ2, elbow (rad)", "tip deflection v_tip (mm)", "joint torques (N·m)"} <= names
    assert set(PANELS.values()) <= _units(names)
    overlaid = [COLORS[k] for k in ("mujoco", "fem", "reference", "tau1", "tau2", "tau1_linear", "tau2_linear")]
    assert len(set(overlaid)) == len(overlaid)                       # no two channels share a colour


def test_compare_recording_has_the_same_layout(tmp_path):
    t = np.linspace(0, 0.1, 11)
    shape = np.zeros((11, 2, 4, 2))
    shape[..., 0] = np.linspace(0, 0.3, 4)
    r = types.SimpleNamespace(time_s=t, theta_fem=np.zeros((11, 2)), theta_mujoco=np.zeros((11, 2)),
                              v_tip_fem=np.zeros(11), v_tip_mujoco=np.zeros(11), torque=np.zeros((11, 2)),
                              shape_fem=shape, shape_mujoco=shape)
    record_comparison(r, tmp_path / "c.rrd", magnify=20.0)
    run = tmp_path / "r.rrd"
    assert main(["run", "--controller", "controllers/recommended.npz", "--duration", "0.2", "--out", str(run)]) == 0
    views = lambda p: {n for n in blueprint_names(p) if n in set(PANELS.values()) or n.startswith("arm")}  # noqa: E731
    assert views(tmp_path / "c.rrd") == views(run)
