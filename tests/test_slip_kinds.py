"""One test per kind of slip a careful engineer could make (issue 19's list), each written for the
behaviour: what an evaluation row means, the acceptance checks' negative paths, atomic text
writes, which arm and which joint."""

import json
import math
import os
import stat
import types
from pathlib import Path

import control
import numpy as np
import pytest

from flexsim.cli import main
from flexsim.errors import SynthesisError
from flexsim.evaluation import load_suite
from flexsim.evaluation.rows import _row_values
from flexsim.evaluation.runner import case_key
from flexsim.strict_json import dumps
from flexsim.synthesis.verify import BOUND_TOLERANCE, hinf_norm, verify

ROOT = Path(__file__).resolve().parent.parent


def test_verification_refuses_a_bound_1_percent_below_the_true_norm():
    G = control.ss([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 0.0], [0.0, 0.0]])   # w, u → z, y
    K = control.ss([], [], [], [[-0.5]])
    v = verify(G, K, 1, 1, 1, 0)
    assert v.gamma == pytest.approx(hinf_norm(control.ss([[-1.5]], [[1.0]], [[1.0]], [[0.0]])), rel=1e-9)
    assert BOUND_TOLERANCE < 0.01
    with pytest.raises(SynthesisError, match="exceeds the LMI bound"):
        verify(G, K, 1, 1, 1, 0, gamma_bound=0.99 * v.gamma)
    verify(G, K, 1, 1, 1, 0, gamma_bound=v.gamma)                       # at the norm: accepted


def test_a_tuned_design_that_missed_a_grid_point_is_refused(monkeypatch):
    import flexsim.design.collocated as col
    import flexsim.design.collocated_tuning as tuning
    from flexsim.design.arm_synthesis import synthesize_collocated
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    def missed(spec, rate_hz, progress=None):
        gains = col.DEFAULT_START
        return gains, {"grid_met": False, "rounds": [{"grid_misses": [(math.radians(60), 0.2, 0.8)]}]}
    monkeypatch.setattr(tuning, "tune_over_grid", missed)
    with pytest.raises(SynthesisError, match="θ2 = 60°, payload 0.2 kg, E × 0.8"):
        synthesize_collocated(load_arm_spec(MOTORS_ARM_SPEC_PATH), "tuned")


def test_a_text_write_failing_midway_leaves_the_old_content_and_no_temporary(tmp_path, monkeypatch):
    from flexsim import atomic

    target = tmp_path / "report.md"
    target.write_text("old report\n")

    class Disk(Exception):
        pass

    real = Path.write_text

    def half(self, text, encoding=None):
        real(self, text[: len(text) // 2], encoding=encoding)           # half written, then the disk is full
        raise Disk("no space left")
    monkeypatch.setattr(Path, "write_text", half)
    with pytest.raises(Disk):
        atomic.write_text_atomic(target, "new report, " * 100)
    monkeypatch.setattr(Path, "write_text", real)
    assert target.read_text() == "old report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def _result(stable=True, settle_at=0.5, peak=0.1):
    t = np.arange(0, 2.0, 1e-3)
    err = np.where(t < settle_at, 1e-2, 1e-5)
    ref = np.zeros((t.size, 2))
    return types.SimpleNamespace(reference_spec=types.SimpleNamespace(end_time_s=0.2),
                                 options=types.SimpleNamespace(disturbance=None), reference=ref,
                                 theta=ref - err[:, None], time_s=t, v_tip=np.zeros(t.size),
                                 torque=np.full((t.size, 2), peak), linear=None, stable=stable, message="diverged",
                                 feedforward=None)


@pytest.mark.parametrize("kw,limit,success", [
    ({}, None, True),
    ({"settle_at": 5.0}, None, False),                                   # never settled
    ({"peak": 0.3}, 0.2, False),                                         # over the torque limit
    ({"peak": 0.2}, 0.2, True),                                          # clipped at the limit, settled
    ({"stable": False}, None, False),
])
def test_success_is_stable_and_settled_and_within_limits(kw, limit, success):
    case = types.SimpleNamespace(torque_limit_nm=limit, rate_hz=1000.0)
    row = _row_values(case, _result(**kw))
    assert row["success"] is success
    assert row["success"] == (row["stable"] and row["settled"] and row["within_limits"])


def test_noisy_cases_have_their_own_seeds_and_edits_invalidate_keys(tmp_path):
    suite = load_suite()
    noisy = [c for c in suite.cases if c.noise_std_rad > 0]
    assert len({c.seed for c in noisy}) == len(noisy) > 1
    ctrl = tmp_path / "pd.npz"
    ctrl.write_bytes((ROOT / "controllers" / "pd.npz").read_bytes())
    k0 = case_key(ctrl, noisy[0], suite.arm_spec)
    data = bytearray(ctrl.read_bytes())
    data[-10] ^= 1                                                        # one bit of the file, in place,
    ctrl.write_bytes(bytes(data))                                         # in the same process
    os.utime(ctrl, ns=(ctrl.stat().st_atime_ns, ctrl.stat().st_mtime_ns + 1000))
    assert case_key(ctrl, noisy[0], suite.arm_spec) != k0


def test_an_edit_to_an_overlays_base_invalidates_keys(tmp_path):
    # the rows of an arm built on a base must be recomputed when the base changes, though the
    # overlay's own bytes did not
    case = load_suite().cases[0]
    base, arm = tmp_path / "base.toml", tmp_path / "arm.toml"
    base.write_text((ROOT / "models" / "two_link.toml").read_text())
    arm.write_text('base = "base.toml"\n[arm]\nname = "arm"\n')
    ctrl = ROOT / "controllers" / "pd.npz"
    k0 = case_key(ctrl, case, arm)
    base.write_text(base.read_text().replace("stiffness_damping_s = 0.0", "stiffness_damping_s = 3e-5"))
    assert case_key(ctrl, case, arm) != k0


def test_rows_with_non_finite_values_are_strict_json():
    text = dumps({"peak_torque_nm": math.nan, "x": math.inf})
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert json.loads(text) == {"peak_torque_nm": None, "x": None}


def test_a_run_uses_the_arm_its_record_names(tmp_path, capsys):
    assert main(["run", "--controller", str(ROOT / "controllers" / "pd.npz"), "--duration", "0.2", "--json",
                 "--out", str(tmp_path / "r.rrd")]) == 0
    assert json.loads(capsys.readouterr().out)["arm_spec"] == "two_link_motors"
    assert main(["run", "--controller", str(ROOT / "controllers" / "h2.npz"), "--duration", "0.2", "--json",
                 "--out", str(tmp_path / "h.rrd")]) == 0
    assert json.loads(capsys.readouterr().out)["arm_spec"] == "two_link_damped"


def test_an_asymmetric_disturbance_moves_the_joint_it_pushes(tmp_path, capsys):
    """A pulse on one joint at a time (measured: elbow pulse → θ1 8.3e-3, θ2 2.2e-2 rad; shoulder
    pulse → θ1 4.3e-3, θ2 3.7e-3 rad): each moves the joint it pushes most, and the elbow pulse
    moves the elbow several times more than the shoulder pulse does — a swapped pulse would show."""
    out = {}
    for pulse in ("0.1,0.05,0,0.02", "0.1,0.05,0.02,0"):
        assert main(["run", "--controller", str(ROOT / "controllers" / "recommended.npz"), "--start", "30deg,60deg",
                     "--target", "30deg,60deg", "--duration", "0.6", "--disturbance", pulse, "--json",
                     "--out", str(tmp_path / f"d{len(out)}.rrd")]) == 0
        out[pulse] = json.loads(capsys.readouterr().out)
    elbow, shoulder = out["0.1,0.05,0,0.02"], out["0.1,0.05,0.02,0"]
    assert elbow["theta2"]["peak_deviation_rad"] > 2 * elbow["theta1"]["peak_deviation_rad"]
    assert shoulder["theta1"]["peak_deviation_rad"] > shoulder["theta2"]["peak_deviation_rad"]
    assert elbow["theta2"]["peak_deviation_rad"] > 4 * shoulder["theta2"]["peak_deviation_rad"]


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_an_atomic_write_has_ordinary_permissions(tmp_path, umask, mode):
    """mkstemp makes 0600: the file written gets 0666 less the umask, as open() would give it."""
    from flexsim import atomic

    old = os.umask(umask)
    try:
        atomic.write_text_atomic(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == mode


def test_a_destination_under_a_file_or_with_an_impossible_name_is_refused(tmp_path):
    from flexsim import atomic
    from flexsim.errors import SpecError

    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(SpecError, match="cannot be checked \\(Not a directory\\)"):
        atomic.check_destination(tmp_path / "notes.txt" / "out.json")
    with pytest.raises(SpecError, match="cannot be checked"):
        atomic.check_destination(tmp_path / ("x" * 300 + ".json"))         # ENAMETOOLONG from lstat


def test_a_folder_that_takes_no_file_is_refused_before_any_work(tmp_path, monkeypatch):
    """Permissions do not tell everything (a read-only mount): the destination check tries a file
    in the folder itself, and only there."""
    import tempfile

    from flexsim import atomic
    from flexsim.errors import SpecError

    def refuse(*a, **k):
        raise OSError(30, "Read-only file system")
    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    with pytest.raises(SpecError, match="cannot be written: Read-only file system"):
        atomic.check_destination(tmp_path / "x.json")
    assert atomic.check_destination(tmp_path / "new" / "deeper" / "x.json")   # a folder still to make: checked above
