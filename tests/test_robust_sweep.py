"""The robust γ/ν trade-off: bounds that hold on every plant (H2 norms recomputed from scipy's
discrete Lyapunov solution), γ that cannot rise as the bound loosens (each design starts from the
previous, feasible for the looser bound), and the command line's refusals."""

import math

import numpy as np
import pytest
import scipy.linalg

from flexsim.cli import main
from flexsim.design.collocated import CollocatedStructure
from flexsim.io.controller_files import read_controller
from flexsim.linear.loop_analysis import GridSpec
from flexsim.design.robust_design import (LoopCondition, RobustTargets, RobustWeights, hardest_conditions,
                                   initial_model_set, with_margin)
from flexsim.design.robust_sweep import robust_tradeoff
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
from flexsim.synthesis.structured import StructuredOptions
from flexsim.tustin import tustin

GRID = GridSpec(theta2_rad=(math.radians(60),), payload_kg=(0.0,), e_factor=(1.0,))
CONDITIONS = (LoopCondition(1000.0, 1),)


def _h2_discrete(P, K, nz_inf, nz2):
    """‖w → z2‖₂ of the lft of discrete plant P and discrete K = (A, B, C, D), by scipy."""
    A, B, C, D = (np.asarray(M) for M in (P.A, P.B, P.C, P.D))
    Ak, Bk, Ck, Dk = K
    ny, nu = Bk.shape[1], Ck.shape[0]
    nw = B.shape[1] - nu
    Bw, Bu = B[:, :nw], B[:, nw:]
    Cz, Cy = C[nz_inf:nz_inf + nz2], C[-ny:]
    Dzw, Dzu, Dyw = D[nz_inf:nz_inf + nz2, :nw], D[nz_inf:nz_inf + nz2, nw:], D[-ny:, :nw]
    Acl = np.block([[A + Bu @ Dk @ Cy, Bu @ Ck], [Bk @ Cy, Ak]])
    Bcl = np.vstack([Bw + Bu @ Dk @ Dyw, Bk @ Dyw])
    Ccl = np.hstack([Cz + Dzu @ Dk @ Cy, Dzu @ Ck])
    Dcl = Dzw + Dzu @ Dk @ Dyw
    X = scipy.linalg.solve_discrete_lyapunov(Acl, Bcl @ Bcl.T)
    return math.sqrt(np.trace(Ccl @ X @ Ccl.T + Dcl @ Dcl.T))


def test_tradeoff_bounds_hold_and_gamma_falls_as_n_grows():
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    start = read_controller("controllers/robust.npz")[1]["robust"]["rounds"][-1]["parameters"]
    ns = (1.2, 4.0)
    res = robust_tradeoff(spec, ns=ns, conditions=CONDITIONS, grid=GRID, start_x=start,
                          options=StructuredOptions(starts=1, rounds=1, max_iterations=6, grid_points=60))
    pts = res["points"]
    assert [p.n for p in pts] == [None, *ns] and all(p.error is None for p in pts)
    basis = res["nu0_bound_basis"]
    assert res["nu0"] == min(p.nu for p in pts) <= basis
    for p in pts[1:]:
        assert p.nu <= p.n * basis * (1 + 1e-6)
    assert pts[2].gamma <= pts[1].gamma * (1 + 1e-9)                # looser bound, no worse γ
    # ν of the last design recomputed independently on every plant of the set
    targets = with_margin(RobustTargets(), 1.03)
    ms = initial_model_set(spec, hardest_conditions(CONDITIONS), GRID, targets, RobustWeights(), True, h2=True)
    st = CollocatedStructure(4, targets.dc_stiffness_nm_rad, 2000.0, tip_feedback=True)
    A, B, C, D = st.matrices(np.asarray(pts[2].parameters))
    nus = [_h2_discrete(P, tustin(A, B, C, D, P.dt), 5, 3) for P in ms.plants]
    assert max(nus) == pytest.approx(pts[2].nu, rel=1e-6)
    assert [c["total"] for c in pts[2].grid] == [1]


@pytest.mark.parametrize("argv,needle", [
    (["sweep", "--start", "controllers/recommended.npz"], "--robust only"),
    (["sweep", "--robust", "--design", "models/design.toml"], "not --robust"),
    (["sweep", "--robust", "--start", "controllers/pd.npz"], "not a robust design"),
])
def test_sweep_robust_refusals(argv, needle, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
