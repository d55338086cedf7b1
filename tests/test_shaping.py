"""Input shapers against their closed forms, the residual vibration of a shaped step on an exactly
known mode against the theory's factor, and a shaped move on the arm's linear twin and on MuJoCo."""

import math

import numpy as np
import pytest

from flexsim.cli import main
from flexsim.io.controller_files import load_controller
from flexsim.errors import SpecError
from flexsim.resources import CONTROLLERS_DIR
from flexsim.motion.shaping import ShapedReference, closed_loop_modes, design_shaper, ei, zv, zvd, zvdd
from flexsim.sim.mujoco_loop import Reference
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2])
def test_closed_forms(zeta):
    w = 20.0
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    half = math.pi / (w * math.sqrt(1 - zeta ** 2))
    s = zv(w, zeta)
    assert s.times_s == pytest.approx((0.0, half)) and s.amplitudes == pytest.approx((1 / (1 + K), K / (1 + K)))
    d = zvd(w, zeta)
    assert d.times_s == pytest.approx((0.0, half, 2 * half))
    assert d.amplitudes == pytest.approx(np.array([1, 2 * K, K * K]) / (1 + K) ** 2)
    dd = zvdd(w, zeta)
    assert dd.amplitudes == pytest.approx(np.array([1, 3 * K, 3 * K * K, K ** 3]) / (1 + K) ** 3)
    for sh in (s, d, dd):
        assert sum(sh.amplitudes) == pytest.approx(1.0)
        assert sh.residual(w, zeta) < 1e-12                              # zero vibration at its mode
    e = ei(w, zeta, 0.05)
    assert sum(e.amplitudes) == pytest.approx(1.0)
    assert e.residual(w, zeta) == pytest.approx(0.05, abs=1e-6)
    h = 1e-4 * w
    assert abs(e.residual(w + h, zeta) - e.residual(w - h, zeta)) < 1e-6   # a flat maximum there
    if zeta == 0:
        assert e.amplitudes == pytest.approx((1.05 / 4, 0.95 / 2, 1.05 / 4))
    # robustness ranks as designed: at a 10 % frequency error ZV > ZVD > ZVDD
    assert s.residual(1.1 * w, zeta) > d.residual(1.1 * w, zeta) > dd.residual(1.1 * w, zeta)


def _residual_amplitude(times, amps, w, zeta, t_end=6.0):
    """Residual oscillation amplitude of a unit-gain second-order system driven by steps at
    ``times`` of size ``amps``, after the last one: exact superposition of step responses."""
    wd = w * math.sqrt(1 - zeta ** 2)
    t = np.linspace(times[-1] + 1e-9, t_end, 20001)
    y = np.zeros_like(t)
    for ti, ai in zip(times, amps):
        tau = t - ti
        y += ai * (1 - np.exp(-zeta * w * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * tau)))
    # envelope-normalized at the last impulse: |y − 1| e^{ζω(t − t_N)} is constant for one mode
    return np.max(np.abs(y - 1) * np.exp(zeta * w * (t - times[-1])))


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
def test_residual_factor_on_an_exactly_known_mode(kind):
    """A shaped step on a mode 10 % off the design: its residual vibration relative to the unshaped
    step's is the shaper's V(ω) (Singer & Seering) — and 0 at the design frequency."""
    w, zeta = 20.0, 0.05
    sh = design_shaper(kind, [(w, zeta)])
    unshaped = _residual_amplitude((0.0,), (1.0,), 1.1 * w, zeta)
    shaped = _residual_amplitude(sh.times_s, sh.amplitudes, 1.1 * w, zeta)
    assert shaped / unshaped == pytest.approx(float(sh.residual(1.1 * w, zeta)), rel=1e-3)
    assert _residual_amplitude(sh.times_s, sh.amplitudes, w, zeta) / _residual_amplitude((0.0,), (1.0,), w, zeta) \
        == pytest.approx(float(sh.residual(w, zeta)), abs=1e-6)


def test_shaped_reference_and_convolution():
    base = Reference((0.0, 0.0), (0.5, -0.5), "quintic", 1.0)
    sh = zv(20.0, 0.1).convolve(zv(80.0, 0.1))
    assert len(sh.times_s) == 4 and sum(sh.amplitudes) == pytest.approx(1.0)
    r = ShapedReference(base, sh)
    assert r.end_time_s == pytest.approx(1.0 + sh.duration_s) and r.profile == "quintic+zv+zv"
    t = np.array([-0.1, 0.0, 0.5, r.end_time_s, r.end_time_s + 1])
    out = r(t)
    np.testing.assert_allclose(out[0], [0, 0])
    np.testing.assert_allclose(out[-2:], [[0.5, -0.5]] * 2)
    assert 0 < out[2, 0] < 0.5
    step = ShapedReference(Reference((0.0, 0.0), (1.0, 1.0), "step"), zv(10.0, 0.0))
    np.testing.assert_allclose(step(np.array([0.0, 0.2, 0.4])), [[0.5, 0.5], [0.5, 0.5], [1.0, 1.0]])


def test_shaping_cuts_the_residual_tip_on_mujoco(tmp_path, capsys):
    """The robust feedback design (the recommended one before the spread design), 0 → (30°, 30°) in 1 s: ZVD on the slowest closed-loop mode at
    the start leaves under a tenth of the unshaped residual tip vibration, on MuJoCo and on the
    linear twin alike (measured 0.38 → 0.019 mm)."""
    import json

    out = {}
    for shaper in ("none", "zvd"):
        assert main(["run", "--controller", "controllers/robust.npz", "--start", "0,0", "--target", "30deg,30deg",
                     "--duration", "2.5", "--shaper", shaper, "--json", "--out", str(tmp_path / f"{shaper}.rrd")]) == 0
        out[shaper] = json.loads(capsys.readouterr().out)
    assert out["zvd"]["tip"]["residual_peak_m"] < 0.1 * out["none"]["tip"]["residual_peak_m"]
    assert out["zvd"]["linear"]["tip"]["residual_peak_m"] < 0.1 * out["none"]["linear"]["tip"]["residual_peak_m"]
    assert out["zvd"]["tip"]["residual_peak_m"] < 2e-5
    ref = out["zvd"]["reference"]
    assert ref["added_s"] < 0.4 and ref["end_s"] == pytest.approx(1.0 + ref["added_s"])
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = load_controller("controllers/robust.npz")
    w, z = closed_loop_modes(spec, K, 1000.0, (0.0, 0.0))[0]
    assert ref["shaper"]["modes"] == [{"omega_rad_s": pytest.approx(w), "zeta": pytest.approx(z)}]


def test_the_recommended_file_shapes_and_feeds_forward_by_its_own_rule(tmp_path, capsys):
    """The recommended controller file as it is, 0 → (30°, 30°) in 1 s on MuJoCo: its own rule
    (ZV at the move's target, rigid feedforward) leaves under 0.05 mm of tip vibration for at most
    0.2 s more, the joints within the 0.01° band; the same file with its rule turned off leaves
    over ten times that."""
    import json

    out = {}
    for flags in ((), ("--shaper", "none", "--feedforward", "none")):
        assert main(["run", "--controller", "controllers/recommended.npz", "--start", "0,0", "--target",
                     "30deg,30deg", "--duration", "2.5", "--json", *flags, "--out", str(tmp_path / f"{len(flags)}.rrd")]) == 0
        out[len(flags)] = json.loads(capsys.readouterr().out)
    own, off = out[0], out[4]
    assert own["reference"]["added_s"] <= 0.2 and own["tip"]["residual_peak_m"] < 5e-5
    assert off["tip"]["residual_peak_m"] > 10 * own["tip"]["residual_peak_m"]
    assert max(abs(m["steady_state_error_rad"]) for m in (own["theta1"], own["theta2"])) < 1.7e-4


def toy_shaper(omega_rad_s, zeta):
    """A toy shaper for the registry's test: two equal impulses a full undamped period apart."""
    from flexsim.motion.shaping import Shaper

    return Shaper((0.0, 2 * math.pi / omega_rad_s), (0.5, 0.5), "toy", ((float(omega_rad_s), float(zeta)),))


def toy_feedforward(spec, reference):
    """A toy feedforward: 1 mN·m on the shoulder, always."""
    return lambda t: np.tile([1e-3, 0.0], (len(np.atleast_1d(t)), 1))


@pytest.fixture
def toys():
    from flexsim import motion_kinds as mk

    mk.register_shaper(mk.ShaperKind("toy", "a toy", "test_shaping:toy_shaper"))
    mk.register_feedforward(mk.FeedforwardKind("toy", "a toy", "test_shaping:toy_feedforward"))
    yield mk
    del mk.SHAPERS["toy"], mk.FEEDFORWARDS["toy"]


def test_a_registered_toy_shaper_and_feedforward_are_one_registration_each(toys):
    """Registered, a shaper and a feedforward are offered by ``flexsim run`` and ``flexsim shape``,
    accepted by a controller's two_dof rule, and designed per move by it: the shaped reference is
    the toy's impulses at the loop's slowest mode, the feedforward the toy's torque; a taken name and
    'none' are refused; unregistered, they are refused again."""
    from flexsim.cli import build_parser
    from flexsim.sim.mujoco_loop import Reference
    from flexsim.motion.two_dof import TwoDof

    parser = build_parser()
    for cmd in (["run", "--controller", "x.npz"], ["shape", "--controller", "x.npz", "--out", "y.npz"]):
        args = parser.parse_args(cmd + ["--shaper", "toy", "--feedforward", "toy"])
        assert (args.shaper, args.feedforward) == ("toy", "toy")
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = load_controller(CONTROLLERS_DIR / "robust.npz")
    plan = TwoDof(shaper="toy", feedforward="toy")
    ref, ff = plan.apply(spec, K, Reference((0.0, 0.0), (0.5, 0.5), "quintic", 1.0), 1000.0)
    (w, z), = closed_loop_modes(spec, K, 1000.0, (0.0, 0.0))[:1]
    assert ref.shaper.kind == "toy" and ref.shaper.times_s == pytest.approx((0.0, 2 * math.pi / w))
    assert np.array_equal(ff(np.array([0.0, 0.3])), [[1e-3, 0.0], [1e-3, 0.0]])
    with pytest.raises(SpecError, match="registered already"):
        toys.register_shaper(toys.ShaperKind("toy", "again", "test_shaping:toy_shaper"))
    with pytest.raises(SpecError, match="not 'none'"):
        toys.register_feedforward(toys.FeedforwardKind("none", "no", "test_shaping:toy_feedforward"))
    del toys.SHAPERS["toy"]
    with pytest.raises(SpecError, match="two_dof shaper 'toy'"):
        TwoDof(shaper="toy")
    toys.register_shaper(toys.ShaperKind("toy", "a toy", "test_shaping:toy_shaper"))
