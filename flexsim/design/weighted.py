"""The arm's generalized plant for synthesis (the paper's Fig. 3–4), and its reduction.

Signals: references r = desired (θ1, θ2); tracking error e = r − θ; the controller measures e
(and optionally v_tip) and commands τ. Performance outputs::

    z∞ = [W1·e; W2·τ; W3·θ]          →  ‖[W1 S; W2 KS; W3 T]‖∞   (mixed sensitivity, Eq. 22)
    z2 = [We·e; c_tip·v_tip; c_τ·τ]  →  ‖T2‖₂                    (a well-posed form of Eq. 20)

The paper's H2 channel taken literally (r → [θ1, θ2, v_tip]) is degenerate: once the rigid poles
are shifted into the left half plane, K = 0 makes it zero, and without an effort term D12 is
rank deficient. Here the H2 channel penalizes the tracking error through a strictly proper
weight We (so the closed loop has no feedthrough to z2), the tip deflection and the effort.

Rigid-body poles: the LMI synthesis needs no assumption on the plant's poles, so by default
(ε = 0) the design plant keeps the true double integrators and every controller is verified
on them. SLICOT's Riccati solvers (python-control's hinfsyn/h2syn) need no invariant zeros on
the imaginary axis: with ``rigid_shift_rad_s`` = ε > 0 the double poles move to s = −ε (modal
stiffness ε² and damping 2ε in the rigid-mode subspace only; flexible modes untouched, as
Φrᵀ M Φf = 0) and both methods apply. Near-origin poles are hard numerics for both: SLICOT's
own closed loop can come out unstable for small ε (seen at ε = 1e-3 and 0.1), and the LMI's
interior-point solve stops about 1 % above the Riccati optimum for ε ≲ 0.01 (0.1 % at ε = 0.3).

Reduction: modal truncation in coordinates (ω η, η̇) keeping the rigid modes and the first
``flexible_modes`` flexible modes; the H∞ error of the truncation is reported, and every
controller is verified on the full-order FEM plant too.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

from flexsim.errors import SpecError
from flexsim.resources import MODELS_DIR
from flexsim.model.spec import read_toml
from flexsim.model.fem import FemModel

__all__ = ["DesignSpec", "load_design_spec", "design_spec_from_dict", "weighted_plant", "weighted_plants", "arm_plant",
           "weights", "WeightedPlants", "DEFAULT_DESIGN_PATH"]

DEFAULT_DESIGN_PATH = MODELS_DIR / "design.toml"


@dataclass(frozen=True)
class DesignSpec:
    """Weights and plant handling of the arm's synthesis problem (see ``models/design.toml``)."""

    rigid_shift_rad_s: float = 0.0
    modal_damping_ratio: float = 0.01
    flexible_modes: int = 6
    measure_v_tip: bool = False
    # W1(s) = (s/M1 + ωb)/(s + ωb·A1): |W1| → 1/A1 at DC, → 1/M1 at high frequency.
    w1_bandwidth_rad_s: float = 8.0
    w1_peak: float = 2.0
    w1_dc_error: float = 1e-3
    # W2(s) = w2·(s/ω2 + 1)/(s/(ω2·M2) + 1): w2 at low frequency rising to w2·M2 above ω2, which
    # keeps control out of the flexible modes the design plant leaves out (spillover).
    w2_per_nm: float = 0.5
    w2_corner_rad_s: float = 100.0
    w2_rise: float = 100.0
    # W3(s) = (s + ωt/M3)/(A3·s + ωt): small at low frequency, 1/A3 at high frequency.
    w3_bandwidth_rad_s: float = 60.0
    w3_low: float = 2.0
    w3_high: float = 0.05
    # H2 channel: We(s) = we_gain·we_corner/(s + we_pole), c_tip (1/m), c_tau (1/(N·m)).
    we_gain: float = 1.0
    we_corner_rad_s: float = 5.0
    we_pole_rad_s: float = 5e-3
    tip_weight_per_m: float = 300.0
    effort_weight_per_nm: float = 0.2
    source: str | None = dataclasses.field(default=None, compare=False)

    def to_dict(self):
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "source"}


_POSITIVE = {f.name for f in dataclasses.fields(DesignSpec)} - {"measure_v_tip", "source", "flexible_modes", "rigid_shift_rad_s",
                                                                 "modal_damping_ratio"}


def load_design_spec(path=None) -> DesignSpec:
    """Read a design spec TOML (flat keys, all optional; default ``models/design.toml``)."""
    path = Path(path) if path is not None else DEFAULT_DESIGN_PATH
    data = read_toml(path, "design spec", "models/design.toml")
    return design_spec_from_dict(data, source=str(path))


def design_spec_from_dict(data, source=None) -> DesignSpec:
    """Validate the flat TOML layout of a design spec."""
    import difflib

    where = f"{source}: " if source else ""
    fields = {f.name: f for f in dataclasses.fields(DesignSpec) if f.name != "source"}
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            close = difflib.get_close_matches(key, fields, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SpecError(f"{where}unknown design key {key!r}{hint}")
        if key == "measure_v_tip":
            if not isinstance(value, bool):
                raise SpecError(f"{where}measure_v_tip = {value!r}: must be true or false")
        elif key == "flexible_modes":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 24:
                raise SpecError(f"{where}flexible_modes = {value!r}: must be a whole number 0 … 24 (the design order "
                                f"is 12 + 2 per mode and the LMI cost grows like order^4; 6 is the default)")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise SpecError(f"{where}{key} = {value!r}: expected a finite number")
            if key in _POSITIVE and value <= 0:
                raise SpecError(f"{where}{key} = {value!r}: must be > 0")
            if key == "rigid_shift_rad_s" and value < 0:
                raise SpecError(f"{where}rigid_shift_rad_s = {value!r}: must be >= 0 (0 keeps the double integrators)")
            if key == "modal_damping_ratio" and not 0 <= value < 1:
                raise SpecError(f"{where}modal_damping_ratio = {value!r}: must be in [0, 1)")
            value = float(value)
        kwargs[key] = value
    return DesignSpec(source=source, **kwargs)


# --- the plant ------------------------------------------------------------------------------------

def arm_plant(fem: FemModel, design: DesignSpec, flexible_modes=None, outputs=("theta1", "theta2", "v_tip")):
    """Modal state space of the arm with shifted rigid poles (shift 0: double integrators) and
    design damping.

    Parameters
    ----------
    flexible_modes : int or None
        Flexible modes kept (None: all, the full-order plant).

    Returns
    -------
    control.StateSpace
        States ordered (ω·η, η̇) per mode, rigid modes first; inputs (tau1, tau2).
    """
    modes = fem.modes
    nflex = modes.shapes.shape[1] if flexible_modes is None else min(flexible_modes, modes.shapes.shape[1])
    Phi = np.hstack([modes.rigid_shapes, modes.shapes[:, :nflex]])
    eps = design.rigid_shift_rad_s
    omega = np.concatenate([np.full(fem.nrigid, eps), modes.omega_rad_s[:nflex]])
    # Modal damping: the FEM's own (βK, modal ζ) plus the design's ratio on flexible modes; the
    # rigid pair gets a critically damped double pole at −ε.
    zeta_fem = np.einsum("ij,ik,kj->j", Phi[:, fem.nrigid:], fem.D, Phi[:, fem.nrigid:]) / (2 * omega[fem.nrigid:])
    zeta = np.concatenate([np.ones(fem.nrigid), zeta_fem + design.modal_damping_ratio])
    m = len(omega)
    A = np.zeros((2 * m, 2 * m))
    B = np.zeros((2 * m, fem.F.shape[1]))
    gamma_in = Phi.T @ fem.F                      # modal input matrix
    # x1 = c η, x2 = η̇ with c = ω for flexible modes (both states then carry the mode's energy
    # on the same scale) and c = 1 for the rigid pair: ẋ1 = c x2, ẋ2 = −(ω²/c) x1 − 2ζω x2 + γᵢ τ
    scale = np.concatenate([np.ones(fem.nrigid), omega[fem.nrigid:]])
    for i in range(m):
        w, c = omega[i], scale[i]
        A[2 * i, 2 * i + 1] = c
        A[2 * i + 1, 2 * i] = -w * w / c
        A[2 * i + 1, 2 * i + 1] = -2 * zeta[i] * w
        B[2 * i + 1] = gamma_in[i]
    rows = np.array([fem.output_rows[o] for o in outputs]) @ Phi
    C = np.zeros((len(outputs), 2 * m))
    C[:, 0::2] = rows / scale
    states = []
    for i in range(m):
        tag = f"rigid{i + 1}" if i < fem.nrigid else f"mode{i - fem.nrigid + 1}"
        states += [f"{tag}_pos", f"{tag}_vel"]
    return control.ss(A, B, C, np.zeros((len(outputs), B.shape[1])), inputs=list(fem.input_names),
                      outputs=list(outputs), states=states, name="arm")


def _diag_tf_ss(num, den, k, name, prefix):
    """k identical SISO weights num/den side by side, as one state space."""
    siso = control.tf2ss(control.tf(num, den))
    A = np.kron(np.eye(k), siso.A)
    B = np.kron(np.eye(k), siso.B)
    C = np.kron(np.eye(k), siso.C)
    D = np.kron(np.eye(k), siso.D)
    return control.ss(A, B, C, D, inputs=[f"{prefix}_in{i + 1}" for i in range(k)],
                      outputs=[f"{prefix}_out{i + 1}" for i in range(k)], name=name)


def weights(design: DesignSpec):
    """W1, W2, W3 and We as SISO transfer functions (applied per joint)."""
    d = design
    s = control.tf("s")
    W1 = (s / d.w1_peak + d.w1_bandwidth_rad_s) / (s + d.w1_bandwidth_rad_s * d.w1_dc_error)
    W2 = d.w2_per_nm * (s / d.w2_corner_rad_s + 1) / (s / (d.w2_corner_rad_s * d.w2_rise) + 1)
    W3 = (s + d.w3_bandwidth_rad_s / d.w3_low) / (d.w3_high * s + d.w3_bandwidth_rad_s)
    We = d.we_gain * d.we_corner_rad_s / (s + d.we_pole_rad_s)
    return {"W1": W1, "W2": W2, "W3": W3, "We": We}


@dataclass(frozen=True)
class WeightedPlants:
    """The generalized plant on the reduced arm (for synthesis) and on the full FEM arm (for
    verification), with the channel sizes."""

    reduced: control.StateSpace
    full: control.StateSpace
    arm_reduced: control.StateSpace
    arm_full: control.StateSpace
    nz_inf: int
    nz2: int
    nmeas: int
    ncon: int
    reduction_error_hinf: float
    design: DesignSpec


def weighted_plant(arm: control.StateSpace, design: DesignSpec) -> control.StateSpace:
    """Generalized plant P: inputs [r1, r2, tau1, tau2], outputs [z∞ (6); z2 (5); y (2 or 3)]."""
    w = weights(design)
    W1 = _diag_tf_ss(w["W1"].num[0][0], w["W1"].den[0][0], 2, "W1", "w1")
    W2 = _diag_tf_ss(w["W2"].num[0][0], w["W2"].den[0][0], 2, "W2", "w2")
    W3 = _diag_tf_ss(w["W3"].num[0][0], w["W3"].den[0][0], 2, "W3", "w3")
    We = _diag_tf_ss(w["We"].num[0][0], w["We"].den[0][0], 2, "We", "we")
    # Assemble by hand: states [arm; W1; W2; W3; We].
    G = arm
    ng, n1, n2, n3, ne = G.nstates, W1.nstates, W2.nstates, W3.nstates, We.nstates
    n = ng + n1 + n2 + n3 + ne
    Cth, Ctip = G.C[:2], G.C[2:3]
    A = np.zeros((n, n))
    Br = np.zeros((n, 2))
    Bu = np.zeros((n, 2))
    i1, i2, i3, ie = ng, ng + n1, ng + n1 + n2, ng + n1 + n2 + n3
    A[:ng, :ng] = G.A
    Bu[:ng] = G.B
    # W1 and We are driven by e = r − θ; W3 by θ.
    A[i1:i2, i1:i2] = W1.A
    A[i1:i2, :ng] = -W1.B @ Cth
    Br[i1:i2] = W1.B
    A[i2:i3, i2:i3] = W2.A          # W2 is driven by τ
    Bu[i2:i3] = W2.B
    A[i3:ie, i3:ie] = W3.A
    A[i3:ie, :ng] = W3.B @ Cth
    A[ie:, ie:] = We.A
    A[ie:, :ng] = -We.B @ Cth
    Br[ie:] = We.B

    # Each output block: (C rows, D from r, D from τ).
    Z = []
    # z∞: W1 e (2), W2 τ (2), W3 θ (2)
    Cz = np.zeros((2, n)); Cz[:, i1:i2] = W1.C; Cz[:, :ng] = -W1.D @ Cth
    Z.append((Cz, W1.D, np.zeros((2, 2))))
    Cz = np.zeros((2, n)); Cz[:, i2:i3] = W2.C
    Z.append((Cz, np.zeros((2, 2)), W2.D))
    Cz = np.zeros((2, n)); Cz[:, i3:ie] = W3.C; Cz[:, :ng] = W3.D @ Cth
    Z.append((Cz, np.zeros((2, 2)), np.zeros((2, 2))))
    # z2: We e (2, strictly proper), c_tip v_tip (1), c_τ τ (2)
    Cz = np.zeros((2, n)); Cz[:, ie:] = We.C
    Z.append((Cz, np.zeros((2, 2)), np.zeros((2, 2))))
    Cz = np.zeros((1, n)); Cz[:, :ng] = design.tip_weight_per_m * Ctip
    Z.append((Cz, np.zeros((1, 2)), np.zeros((1, 2))))
    Z.append((np.zeros((2, n)), np.zeros((2, 2)), design.effort_weight_per_nm * np.eye(2)))
    # y: e (2) [and v_tip]
    Cy = np.zeros((2, n)); Cy[:, :ng] = -Cth
    Y = [(Cy, np.eye(2), np.zeros((2, 2)))]
    ylabels = ["e1", "e2"]
    if design.measure_v_tip:
        Cy = np.zeros((1, n)); Cy[:, :ng] = Ctip
        Y.append((Cy, np.zeros((1, 2)), np.zeros((1, 2))))
        ylabels.append("v_tip_meas")
    C = np.vstack([b[0] for b in Z + Y])
    D = np.vstack([np.hstack([b[1], b[2]]) for b in Z + Y])
    zlabels = ["W1e1", "W1e2", "W2tau1", "W2tau2", "W3th1", "W3th2", "Wee1", "Wee2", "tip", "ctau1", "ctau2"]
    return control.ss(A, np.hstack([Br, Bu]), C, D, inputs=["r1", "r2", "tau1", "tau2"],
                      outputs=zlabels + ylabels, name="P")


def weighted_plants(fem: FemModel, design: DesignSpec) -> WeightedPlants:
    """Reduced and full-order generalized plants of the arm, and the reduction error."""
    arm_red = arm_plant(fem, design, design.flexible_modes)
    arm_full = arm_plant(fem, design, None)
    # Modal truncation: the error system is exactly the discarded modes (the rigid and kept modes
    # cancel, including the double integrators, which would make a difference of the two systems
    # look infinite). Its H∞ norm is finite whenever the discarded modes are damped.
    k = arm_red.nstates
    if arm_full.nstates > k:
        A, B, C = (np.asarray(M) for M in (arm_full.A, arm_full.B, arm_full.C))
        err = control.norm(control.ss(A[k:, k:], B[k:], C[:, k:], 0), "inf", print_warning=False)
    else:
        err = 0.0
    P_red = weighted_plant(arm_red, design)
    P_full = weighted_plant(arm_full, design)
    nmeas = 3 if design.measure_v_tip else 2
    return WeightedPlants(P_red, P_full, arm_red, arm_full, 6, 5, nmeas, 2, float(err), design)
