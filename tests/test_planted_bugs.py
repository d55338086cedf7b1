"""Tests aimed at the bugs that matter and that a suite can miss: each fails if the code is wrong
in a plausible way (a swapped channel, a profile that does not come to rest, a shape at the wrong
angle, a synthesis that skips its verification)."""

import math

import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.model.fem import arm_shape
from flexsim.io.record import record_run, to_view_xy
from flexsim.sim.mujoco_loop import Reference, rigid_shape


def test_quintic_comes_to_rest_at_both_ends():
    ref = Reference((0.1, -0.4), (0.9, 0.6), "quintic", 1.3)
    h = 1e-5
    for t in (0.0, 1.3):
        y = ref(np.array([t - 2 * h, t - h, t, t + h, t + 2 * h]))
        vel = (y[3] - y[1]) / (2 * h)
        acc = (y[3] - 2 * y[2] + y[1]) / h**2
        np.testing.assert_allclose(vel, 0.0, atol=1e-6)
        np.testing.assert_allclose(acc, 0.0, atol=1e-3)
    np.testing.assert_allclose(ref(np.array([0.0, 0.65, 1.3, 2.0])),
                               [[0.1, -0.4], [0.5, 0.1], [0.9, 0.6], [0.9, 0.6]], atol=1e-12)
    # Peak speed of a quintic is 15/8 of the mean speed, at mid-move.
    t = np.linspace(0, 1.3, 13001)
    v = np.gradient(ref(t)[:, 0], t)
    np.testing.assert_allclose(v.max(), 15 / 8 * 0.8 / 1.3, rtol=1e-4)


def test_rigid_and_fem_shapes_at_hand_computed_points(paper_spec):
    L1, L2 = paper_spec.link1.length_m, paper_spec.link2.length_m
    th1, th2 = math.radians(30), math.radians(60)
    pts = rigid_shape(paper_spec, np.array([[th1, th2]]))[0, 0]
    np.testing.assert_allclose(pts[0], [0, 0], atol=1e-15)
    np.testing.assert_allclose(pts[1], [L1 * math.cos(th1), L1 * math.sin(th1)], atol=1e-15)
    np.testing.assert_allclose(pts[2], [L1 * math.cos(th1) + L2 * math.cos(th1 + th2),
                                        L1 * math.sin(th1) + L2 * math.sin(th1 + th2)], atol=1e-15)
    n = paper_spec.elements_per_link
    q = np.zeros(2 * (2 * n + 1))
    q[0], q[2 * n + 1] = th1, th2
    fem = arm_shape(paper_spec, q)
    np.testing.assert_allclose(fem[1][-1], pts[2], atol=1e-12)      # undeformed FEM arm: same tip
    # rerun's 2D views have +y down: a point above the shoulder is drawn above it.
    np.testing.assert_allclose(to_view_xy(np.array([[0.3, 0.2]])), [[0.3, -0.2]])


def test_recording_reads_back_channel_by_channel(tmp_path):
    """θ1 ≠ θ2 and τ1 ≠ τ2 in the run: a swapped channel in the recording is caught."""
    from rerun.chunk import RrdReader

    from flexsim.sim.mujoco_loop import RunResult

    k = 200
    t = np.arange(k) * 1e-3
    theta = np.column_stack([0.1 + 0.5 * t, -0.3 + 2.0 * t**2])
    tau = np.column_stack([np.sin(9 * t), 0.2 * np.cos(5 * t)])
    line = np.stack([np.linspace(0, 0.3, 4), np.zeros(4)], axis=-1)          # a straight link along x
    shape = np.broadcast_to(np.stack([line, line + [0.3, 0.0]]), (k // 5, 2, 4, 2)).copy()
    rigid = np.broadcast_to(np.array([[[0, 0], [0.3, 0], [0.6, 0]]]), (k // 5, 1, 3, 2)).astype(float)
    v_tip = 1e-3 * np.sin(40 * t)
    twin = {"theta": theta * 0.9, "v_tip": 0.5 * v_tip, "torque": tau[:, ::-1].copy()}
    r = RunResult(t, theta + 0.01, theta, v_tip, tau, t[::5], shape, rigid, twin, {}, {}, True)
    path = record_run(r, tmp_path / "r.rrd")
    got = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static:
            continue
        b = chunk.to_record_batch()
        if "Scalars:scalars" in b.schema.names:
            vals = np.array(b.column("Scalars:scalars").to_pylist(), float)
            got.setdefault(chunk.entity_path, []).append(vals)
    got = {e: np.concatenate(v) for e, v in got.items()}
    np.testing.assert_allclose(got["/signals/theta1/mujoco"][:, 0], theta[:, 0])
    np.testing.assert_allclose(got["/signals/theta2/mujoco"][:, 0], theta[:, 1])
    np.testing.assert_allclose(got["/signals/theta1/reference"][:, 0], theta[:, 0] + 0.01)
    np.testing.assert_allclose(got["/signals/torque/mujoco"], tau)          # columns τ1, τ2 in order
    np.testing.assert_allclose(got["/signals/v_tip/mujoco"][:, 0], 1e3 * v_tip)         # the panel is in mm
    np.testing.assert_allclose(got["/signals/v_tip/linear"][:, 0], 1e3 * twin["v_tip"])
    np.testing.assert_allclose(got["/signals/theta2/linear"][:, 0], twin["theta"][:, 1])
    np.testing.assert_allclose(got["/signals/torque/linear"], twin["torque"])


def test_synthesis_calls_its_verification_and_obeys_it(monkeypatch):
    """A synthesis that skipped verification would return this controller; it must refuse it."""
    import control

    from flexsim.synthesis import hinfsyn_lmi, lmi

    A = np.array([[0.0, 1.0], [-1.0, -0.2]])
    P = control.ss(A, np.array([[0, 0], [1, 1.0]]), np.array([[1.0, 0], [1.0, 0]]), np.array([[0, 0.1], [0.1, 0]]))
    calls = []

    def refuse(*args, **kwargs):
        calls.append(1)
        raise SynthesisError("planted: verification refuses")

    monkeypatch.setattr(lmi, "verify", refuse)
    with pytest.raises(SynthesisError, match="planted"):
        hinfsyn_lmi(P, 1, 1)
    assert calls


def test_mujoco_arm_shape_at_rest_is_the_rigid_arm(paper_spec):
    """The shapes a run records (MuJoCo sites) at rest, at a configuration, against the rigid arm
    computed by hand: root, elbow and tip where trigonometry puts them."""
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.sim.mujoco_loop import _shapes

    arm = MujocoArm.from_spec(paper_spec)
    th1, th2 = math.radians(-40), math.radians(110)
    xy = _shapes(arm, arm.rest_qpos((th1, th2))[None])[0]          # (2 links, points, 2)
    L1, L2 = paper_spec.link1.length_m, paper_spec.link2.length_m
    elbow = np.array([L1 * math.cos(th1), L1 * math.sin(th1)])
    tip = elbow + L2 * np.array([math.cos(th1 + th2), math.sin(th1 + th2)])
    np.testing.assert_allclose(xy[0, 0], [0, 0], atol=1e-12)
    np.testing.assert_allclose(xy[0, -1], elbow, atol=1e-9)
    np.testing.assert_allclose(xy[1, 0], elbow, atol=1e-9)
    np.testing.assert_allclose(xy[1, -1], tip, atol=1e-9)


def test_recorded_arm_views_read_back_against_the_shapes(tmp_path):
    """The true-scale view holds the shapes as they are, the magnified view the deflection × 20,
    both y-flipped into rerun's view coordinates; a bent link tells the two apart."""
    from rerun.chunk import RrdReader

    from flexsim.io.record import magnify_deflection
    from flexsim.sim.mujoco_loop import RunResult

    k = 50
    t = np.arange(k) * 1e-3
    x = np.linspace(0, 0.3, 4)
    link1 = np.stack([x, 0.3 * x], axis=-1)                                   # rising: the y-flip shows
    link2 = np.stack([0.3 + x, 0.09 + 0.3 * x + 2e-3 * np.sin(np.pi * x / 0.3)], axis=-1)   # a bent link 2
    shape = np.broadcast_to(np.stack([link1, link2]), (k // 5, 2, 4, 2)).copy()
    rigid = np.broadcast_to(np.array([[[0, 0], [0.3, 0.09], [0.6, 0.18]]]), (k // 5, 1, 3, 2)).astype(float)
    r = RunResult(t, np.zeros((k, 2)), np.zeros((k, 2)), np.zeros(k), np.zeros((k, 2)), t[::5], shape, rigid,
                  {}, {}, {}, True)
    path = record_run(r, tmp_path / "r.rrd", magnify=20.0)
    strips = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        b = chunk.to_record_batch()
        if not chunk.is_static and "LineStrips2D:strips" in b.schema.names:
            strips.setdefault(chunk.entity_path, []).extend(b.column("LineStrips2D:strips").to_pylist())
    flip = np.array([1.0, -1.0])
    true = np.array(strips["/arm/mujoco"][0], float)
    magnified = np.array(strips["/arm_magnified/mujoco"][0], float)
    np.testing.assert_allclose(true, shape[0] * flip, atol=1e-6)
    np.testing.assert_allclose(magnified, magnify_deflection(shape, 20.0)[0] * flip, atol=1e-6)
    assert np.abs(magnified - true).max() > 10 * 2e-3 * 0.5                  # the magnification is there


def test_the_magnified_view_in_closed_form():
    """Each link's deflection w(x) from its root tangent, scaled; link 2 rides on link 1's
    magnified tip: P = x·u1 + s·w1·n1, Q = p_tip + (s − 1)·w1(L)·n1 + y·u2 + s·w2·n2."""
    from flexsim.io.record import magnify_deflection

    def frame(angle):
        return np.array([math.cos(angle), math.sin(angle)]), np.array([-math.sin(angle), math.cos(angle)])

    x, w1 = np.array([0.0, 0.1, 0.2, 0.3]), np.array([0.0, 0.0, 1e-3, 3e-3])
    y, w2 = np.array([0.0, 0.1, 0.2, 0.3]), np.array([0.0, 0.0, 2e-3, -5e-3])
    (u1, n1), (u2, n2) = frame(0.4), frame(1.3)
    p = x[:, None] * u1 + w1[:, None] * n1
    q = p[-1] + y[:, None] * u2 + w2[:, None] * n2
    shape = np.stack([p, q])[None]
    for s in (1.0, 20.0, -3.0):
        P = x[:, None] * u1 + s * w1[:, None] * n1
        Q = p[-1] + (s - 1.0) * w1[-1] * n1 + y[:, None] * u2 + s * w2[:, None] * n2
        np.testing.assert_allclose(magnify_deflection(shape, s)[0], np.stack([P, Q]), atol=1e-13)


def test_a_recording_frames_the_workspace_and_names_and_colours_every_series(tmp_path):
    """Both arm views framed on the arm's whole reach (1.08 × its farthest rigid point, here 0.5 m),
    every series named, and every overlaid channel of a panel in a colour of its own."""
    from rerun.chunk import RrdReader

    from flexsim.sim.mujoco_loop import RunResult

    k = 20
    t = np.arange(k) * 1e-3
    line = np.stack([np.linspace(0, 0.25, 4), np.zeros(4)], axis=-1)
    shape = np.broadcast_to(np.stack([line, line + [0.25, 0.0]]), (k // 5, 2, 4, 2)).copy()
    rigid = np.broadcast_to(np.array([[[0, 0], [0.25, 0], [0.5, 0]]]), (k // 5, 1, 3, 2)).astype(float)
    twin = {"theta": np.zeros((k, 2)), "v_tip": np.zeros(k), "torque": np.zeros((k, 2))}
    path = record_run(RunResult(t, np.zeros((k, 2)), np.zeros((k, 2)), np.zeros(k), np.zeros((k, 2)), t[::5],
                                shape, rigid, twin, {}, {}, True), tmp_path / "r.rrd")
    reader = RrdReader(str(path))
    bounds = [b.column("VisualBounds2D:range").to_pylist()[0][0] for store in reader.blueprints()
              for b in (c.to_record_batch() for c in reader.stream(store=store).to_chunks())
              if "VisualBounds2D:range" in b.schema.names]
    assert len(bounds) == 2
    for b in bounds:
        assert b["x_range"] == pytest.approx([-0.54, 0.54]) and b["y_range"] == pytest.approx([-0.54, 0.54])
    series = {}
    for c in reader.stream().to_chunks():
        b = c.to_record_batch()
        if c.is_static and "SeriesLines:names" in b.schema.names:
            series[c.entity_path] = (b.column("SeriesLines:names").to_pylist()[0],
                                     b.column("SeriesLines:colors").to_pylist()[0])
    assert series["/signals/theta1/reference"][0] == ["reference"]
    assert series["/signals/theta1/mujoco"][0] == ["MuJoCo"] and series["/signals/theta1/linear"][0] == ["linear FEM"]
    for panel in ("theta1", "theta2", "v_tip", "torque"):
        colours = [col for e, (_, cols) in series.items() if e.startswith(f"/signals/{panel}/") for col in cols]
        assert len(colours) == len(set(colours)) >= 2, panel
