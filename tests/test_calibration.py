"""Grey-box calibration (``flexsim identify``): the whole chain — excitation, simulated rig log, fit on
MuJoCo with mujoco.sysid, overlay — on an arm whose parameters the fit is not told, small and fast."""

import math

import numpy as np
import pytest

from flexsim.identify.calibration import PARAMETERS, Experiment, _correlation_time, calibrate, write_overlay
from flexsim.io.controller_files import read_controller
from flexsim.errors import SpecError
from flexsim.identify.excitation import excitation, read_plan, run_excitation, write_plan
from flexsim.io.logs import log_from_run, read_log, write_log
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.resources import CONTROLLERS_DIR, MODELS_DIR
from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict, load_arm_spec


CONTROLLER = str(CONTROLLERS_DIR / "rig_robust.npz")


def _rig(segments, edits=None):
    d = arm_spec_as_dict(load_arm_spec(MODELS_DIR / "two_link_rig.toml"))
    d["discretization"]["segments_per_link"] = segments
    for (section, key), v in (edits or {}).items():
        d.setdefault(section, {})[key] = v
    return arm_spec_from_dict(d, source=str(MODELS_DIR / "two_link_rig.toml"))


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """A 1.5 s multisine on a 6-segment rig with link 2 6 % stiffer, 15 g of payload and a
    one-sample sensor delay (its gauge noise, encoder counts and friction as the rig's), logged
    and read back as a lab would."""
    truth = _rig(6, {("link2", "youngs_modulus_pa"): 113.8e9 * 1.06, ("inertia", "payload_mass_kg"): 0.015,
                     ("sensors", "delay_samples"): 1})
    K, _ = read_controller(CONTROLLER)
    torques = excitation("multisine", 1.5, 1000.0, (1.0, 80.0), 0.01)
    at = truth.initial_angles_rad
    run = run_excitation(truth, MujocoArm.from_spec(truth), K, at, torques, 1000.0, 0.1)
    folder = tmp_path_factory.mktemp("calibration")
    write_log(log_from_run(run.result, truth, CONTROLLER), folder / "log.csv")
    write_plan(folder / "plan.csv", torques, 1000.0, {"controller": CONTROLLER, "at_rad": list(at)})
    exc, rate, prov = read_plan(folder / "plan.csv")
    assert rate == pytest.approx(1000.0) and np.allclose(exc, torques, rtol=0, atol=1e-15)
    return Experiment(read_log(folder / "log.csv"), exc, prov["controller"], tuple(prov["at_rad"])), truth, folder


def test_the_fit_recovers_what_it_was_not_told(experiment):
    """From the 4-segment model at its nominal values (E2 6 % low, no payload, no delay): E2 within
    1 %, the payload within 2 g, the delay to the sample (the profile's cost at 1 sample far below
    0 and 2); every channel's NRMSE falls 4× or more, to under 0.1 on the angles and 0.25 on the
    strains (the 4-segment chain's root strain is not the 6-segment one's: what is left)."""
    exp, truth, _ = experiment
    cal = calibrate(exp, _rig(4), ["E2", "payload", "delay"], max_iter=12, nthread=1)
    assert cal.values["delay"] == 1
    assert cal.delay_costs[1] < 0.2 * min(cal.delay_costs[0], cal.delay_costs.get(2, math.inf))
    assert cal.values["E2"] == pytest.approx(truth.link2.youngs_modulus_pa, rel=0.01)
    assert abs(cal.values["payload"] - 0.015) < 2e-3
    for c, most in (("theta1", 0.1), ("theta2", 0.1), ("strain_root1", 0.25), ("strain_root2", 0.25)):
        assert cal.nrmse_after[c] < min(most, cal.nrmse_before[c] / 4)
    spec = arm_spec_from_dict(cal.spec_dict)
    assert spec.sensors.delay_samples == 1 and spec.payload_mass_kg == pytest.approx(cal.values["payload"])
    # the 95 % intervals (the log's noise through the loop, widened by the residual's correlation):
    # finite, and narrower than what the fit moved — the model's own 4-segment error is not in them
    assert 0 < cal.intervals["E2"] < 0.01 * cal.values["E2"] and 0 < cal.intervals["payload"] < 1e-3


def test_the_overlay_loads_as_the_calibrated_spec(tmp_path):
    """The overlay names its base relative to itself and changes only what was fitted: loading it
    gives the fitted values (a pair's other joint kept) and the base's others, bit for bit; it
    says where it came from and what each value's interval is."""
    from flexsim.identify.calibration import Calibration

    base_path = MODELS_DIR / "two_link_rig.toml"
    base = load_arm_spec(base_path)
    d = arm_spec_as_dict(base)
    d["inertia"]["payload_mass_kg"] = 0.0123
    d["actuators"]["coulomb_nm"] = [2.5e-3, d["actuators"]["coulomb_nm"][1]]
    d["sensors"]["delay_samples"] = 1
    names = ("payload", "coulomb1", "delay")
    cal = Calibration(names=names, nominal={"payload": 0.0, "coulomb1": 2e-3, "delay": 0},
                      values={"payload": 0.0123, "coulomb1": 2.5e-3, "delay": 1},
                      intervals={"payload": 4e-4, "coulomb1": 6e-5, "delay": 0.0},
                      units={"payload": "kg", "coulomb1": "N·m", "delay": "samples"}, spec_dict=d,
                      nrmse_before={"theta1": 0.5}, nrmse_after={"theta1": 0.05},
                      provenance={"log": {"made_by": "a test"}, "controller": "rig_robust.npz"})
    (tmp_path / "sub").mkdir()
    out = write_overlay(cal, tmp_path / "sub" / "calibrated.toml", base_path)
    loaded = load_arm_spec(out)
    assert loaded.payload_mass_kg == 0.0123 and loaded.sensors.delay_samples == 1
    assert loaded.actuators.coulomb_nm == (2.5e-3, base.actuators.coulomb_nm[1])
    assert loaded.replace(payload_mass_kg=base.payload_mass_kg, name=base.name, source=None,
                          actuators=base.actuators, sensors=base.sensors) == base.replace(source=None)
    text = out.read_text(encoding="utf-8")
    assert "# payload: 0.0123 ± 0.0004 kg (nominal 0)" in text and '"made_by": "a test"' in text
    assert 'base = "../' in text


def test_bad_parameter_names_and_plans_are_refused(experiment):
    exp, _, _ = experiment
    base = _rig(4)
    with pytest.raises(SpecError, match="unknown parameter 'E3'"):
        calibrate(exp, base, ["E3"])
    with pytest.raises(SpecError, match="name the parameters"):
        calibrate(exp, base, [])
    with pytest.raises(SpecError, match="plan has 10 samples and the log 1500"):
        calibrate(Experiment(exp.log, exp.excitation_nm[:10], exp.controller, exp.at_rad), base, ["payload"])
    assert {"E1", "E2", "beta", "payload", "coulomb1", "coulomb2"} <= set(PARAMETERS)


def test_correlation_time_of_white_and_of_smoothed_noise():
    """White noise: about one sample; noise through a moving average of m samples: about m (its
    integrated autocorrelation time, 1 + 2 Σ (1 − k/m))."""
    rng = np.random.default_rng(1)
    w = rng.normal(size=40000)
    assert _correlation_time(w, 1) == pytest.approx(1.0, abs=0.1)
    m = 8
    smooth = np.convolve(w, np.ones(m) / m, mode="valid")
    assert _correlation_time(smooth, 1) == pytest.approx(m, rel=0.15)
    assert _correlation_time(np.concatenate([w[:20000], smooth[:20000]]), 2) == pytest.approx(m, rel=0.15)
