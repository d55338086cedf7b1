"""Finite-element linear model of the planar two-link flexible arm (the paper's section II).

Each link is ``n`` Euler–Bernoulli elements with cubic Hermite shape functions and nodal (v, φ)
per node, in a clamped-hub frame: v = v' = 0 at the link's root, whose rotation is the joint
coordinate. The elbow motor's stator is fixed to link 1's tip, so link 2's root frame turns with
θ1 + θ2 plus link 1's tip slope; θ2 is measured relative to that tip. Coordinates follow Eq. 1::

    q = [θ1, v1, φ1, …, vn, φn | θ2, v1, φ1, …, vn, φn]

The kinetic energy comes from the full planar kinematics of both links; linearized at rest about
a configuration it gives M(θ2) q̈ + D q̇ + K q = F τ (no velocity terms survive at rest and θ1
drops out in the horizontal plane), and the state space of Eq. 10 with x = [q; q̇].

Everything here is a pure function of the spec; :func:`arm_fem` is the entry point.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from typing import NamedTuple

import numpy as np
import scipy.linalg

from flexsim.errors import SpecError
from flexsim.model.spec import ArmSpec, LinkSpec

__all__ = [
    "FemModel", "ModalAnalysis", "arm_fem", "link_fem", "link_stiffness", "arm_shape",
    "OUTPUTS", "hermite",
]

#: Outputs :meth:`FemModel.state_space` can produce (all are linear in q):
OUTPUTS = {
    "theta1": "shoulder angle (rad)",
    "theta2": "elbow angle relative to link 1's tip (rad)",
    "v_tip": "link 2 tip deflection in its root frame, Eq. 11 (m)",
    "v_tip1": "link 1 tip deflection in its root frame (m)",
    "tip_x": "link 2 tip x displacement from the nominal configuration (m)",
    "tip_y": "link 2 tip y displacement from the nominal configuration (m)",
    "strain_root1": "bending strain at link 1's root surface, (h/2)·v''(0) (1)",
    "strain_root2": "bending strain at link 2's root surface, (h/2)·v''(0) (1)",
    "lateral_tip1": "link 1 tip displacement along link 1's normal n1 (m): L1·θ1 + v1(L1)",
    "lateral_tip2": "link 2 tip displacement along link 2's normal n2 (m): cos θ2·(L1·θ1 + v1(L1)) + L2·α2 + v2(L2)",
    "accel_tip1": "link 1 tip lateral acceleration (m/s²): what a tip accelerometer reads, d²/dt² lateral_tip1",
    "accel_tip2": "link 2 tip lateral acceleration (m/s²): d²/dt² lateral_tip2",
}

#: Outputs that are accelerations: rows of q̈, so of the state and the torques (a feedthrough that
#: the rig's current loop or the accelerometers' filter turns into states).
ACCELERATIONS = {"accel_tip1": "lateral_tip1", "accel_tip2": "lateral_tip2"}

_GAUSS_XI, _GAUSS_W = np.polynomial.legendre.leggauss(4)  # exact for the degree-6 mass integrands
_GAUSS_XI = 0.5 * (_GAUSS_XI + 1.0)
_GAUSS_W = 0.5 * _GAUSS_W


def hermite(xi, le):
    """Cubic Hermite shape functions of a beam element and their x-derivatives.

    Parameters
    ----------
    xi : array_like
        Position along the element as a fraction of its length, 0…1.
    le : float
        Element length (m).

    Returns
    -------
    N, dN, d2N : ndarray, shape (len(xi), 4)
        Values, first and second derivatives (per metre) for the DOFs (v_a, φ_a, v_b, φ_b).
    """
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    N = np.stack([1 - 3 * xi**2 + 2 * xi**3, le * (xi - 2 * xi**2 + xi**3),
                  3 * xi**2 - 2 * xi**3, le * (-xi**2 + xi**3)], axis=-1)
    dN = np.stack([(-6 * xi + 6 * xi**2) / le, 1 - 4 * xi + 3 * xi**2,
                   (6 * xi - 6 * xi**2) / le, -2 * xi + 3 * xi**2], axis=-1)
    d2N = np.stack([(-6 + 12 * xi) / le**2, (-4 + 6 * xi) / le,
                    (6 - 12 * xi) / le**2, (-2 + 6 * xi) / le], axis=-1)
    return N, dN, d2N


def _element_dofs(e):
    """Indices of element e's (v_a, φ_a, v_b, φ_b) among a link's 2n nodal DOFs (root removed)."""
    return np.arange(2 * e - 2, 2 * e + 2)


def link_stiffness(link: LinkSpec, elements: int) -> np.ndarray:
    """Bending stiffness of one clamped-root link over its 2n nodal DOFs (v1, φ1, …, vn, φn)."""
    le = link.length_m / elements
    k = link.flexural_rigidity_n_m2 / le**3 * np.array(
        [[12, 6 * le, -12, 6 * le], [6 * le, 4 * le**2, -6 * le, 2 * le**2],
         [-12, -6 * le, 12, -6 * le], [6 * le, 2 * le**2, -6 * le, 4 * le**2]])
    K = np.zeros((2 * elements + 2, 2 * elements + 2))
    for e in range(elements):
        idx = np.arange(2 * e, 2 * e + 4)
        K[np.ix_(idx, idx)] += k
    return K[2:, 2:]


def _link_quadrature(link: LinkSpec, elements: int):
    """Gauss points of a link: positions x (m), weights (m) and rows mapping nodal DOFs to v(x)."""
    le = link.length_m / elements
    N, _, _ = hermite(_GAUSS_XI, le)
    xs, ws, rows = [], [], []
    for e in range(elements):
        full = np.zeros((len(_GAUSS_XI), 2 * elements + 2))
        full[:, 2 * e:2 * e + 4] = N
        xs.append((e + _GAUSS_XI) * le)
        ws.append(_GAUSS_W * le)
        rows.append(full[:, 2:])
    return np.concatenate(xs), np.concatenate(ws), np.concatenate(rows)


@dataclass(frozen=True)
class ModalAnalysis:
    """Undamped modes of K φ = ω² M φ, flexible modes ascending.

    Attributes
    ----------
    frequencies_hz, omega_rad_s : ndarray, shape (nflex,)
    damping_ratio : ndarray, shape (nflex,)
        φᵢᵀ D φᵢ / (2 ωᵢ): exact for the damping laws the spec allows (βK plus modal ζ).
    shapes : ndarray, shape (ndof, nflex)
        Mass-normalized flexible mode shapes (φᵀ M φ = I).
    rigid_shapes : ndarray, shape (ndof, nrigid)
        Mass-normalized zero-frequency modes: the rigid joint rotations.
    coordinate_names : tuple of str
    """

    frequencies_hz: np.ndarray
    omega_rad_s: np.ndarray
    damping_ratio: np.ndarray
    shapes: np.ndarray
    rigid_shapes: np.ndarray
    coordinate_names: tuple


def _modes(M, K, D, nrigid, names):
    w2, phi = scipy.linalg.eigh(K, M)
    order = np.argsort(w2)
    w2, phi = w2[order], phi[:, order]
    omega = np.sqrt(np.clip(w2[nrigid:], 0.0, None))
    flex = phi[:, nrigid:]
    zeta = np.einsum("ij,ik,kj->j", flex, D, flex) / (2 * omega)
    return ModalAnalysis(omega / (2 * np.pi), omega, zeta, flex, phi[:, :nrigid], tuple(names))


@dataclass(frozen=True)
class FemModel:
    """Linearized FEM model M q̈ + D q̇ + K q = F τ at one configuration.

    Attributes
    ----------
    M, D, K : ndarray, shape (ndof, ndof)
    F : ndarray, shape (ndof, ninputs)
    output_rows : dict of str to ndarray, shape (ndof,)
        y = row · q for each named position output.
    coordinate_names, input_names : tuple of str
    nrigid : int
        Number of zero-frequency (rigid joint) modes.
    theta_rad : tuple of float
        Configuration the model is linearized at.
    elements_per_link : int
        Euler–Bernoulli elements per link.
    spec : ArmSpec or None
    """

    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    F: np.ndarray
    output_rows: dict
    coordinate_names: tuple
    input_names: tuple
    nrigid: int
    theta_rad: tuple
    elements_per_link: int
    spec: ArmSpec | None = None

    @property
    def ndof(self) -> int:
        return self.M.shape[0]

    @cached_property
    def modes(self) -> ModalAnalysis:
        return _modes(self.M, self.K, self.D, self.nrigid, self.coordinate_names)

    def state_matrices(self, outputs=("theta1", "theta2", "v_tip")) -> "PlantMatrices":
        """A, B, C of :meth:`state_space` without python-control (what a run's linear twin needs)."""
        unknown = [o for o in outputs if o not in self.output_rows and o not in ACCELERATIONS]
        if unknown:
            raise SpecError(f"unknown FEM output(s) {unknown}; available: {', '.join([*self.output_rows, *ACCELERATIONS])}")
        n = self.ndof
        Minv_K = np.linalg.solve(self.M, self.K)
        Minv_D = np.linalg.solve(self.M, self.D)
        Minv_F = np.linalg.solve(self.M, self.F)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv_K, -Minv_D]])
        B = np.vstack([np.zeros_like(self.F), Minv_F])
        C = np.zeros((len(outputs), 2 * n))
        D = np.zeros((len(outputs), self.F.shape[1]))
        for i, o in enumerate(outputs):
            if o in ACCELERATIONS:              # a q̈ row: −r·M⁻¹(K q + D q̇) + r·M⁻¹F u
                r = self.output_rows[ACCELERATIONS[o]]
                C[i] = np.concatenate([-r @ Minv_K, -r @ Minv_D])
                D[i] = r @ Minv_F
            else:
                C[i, :n] = self.output_rows[o]
        return _with_rig(PlantMatrices(A, B, C), self.spec, outputs, D)

    def state_space(self, outputs=("theta1", "theta2", "v_tip"), name="arm_fem") -> "control.StateSpace":
        """The state space of Eq. 10, x = [q; q̇], with named signals.

        Parameters
        ----------
        outputs : sequence of str
            Any of :data:`OUTPUTS` (for this model), in the order wanted.
        """
        import control

        A, B, C = self.state_matrices(outputs)
        states = (list(self.coordinate_names) + [f"d{c}" for c in self.coordinate_names]
                  + list(_rig_state_names(self.spec, outputs)))
        return control.ss(A, B, C, np.zeros((len(outputs), self.F.shape[1])),
                          inputs=list(self.input_names), outputs=list(outputs), states=states,
                          name=name)

    def static_deflection(self, load):
        """Solve K q = load on the flexible coordinates, with the joint coordinates held at zero."""
        free = [i for i, c in enumerate(self.coordinate_names) if not c.startswith("theta")]
        q = np.zeros(self.ndof)
        q[free] = np.linalg.solve(self.K[np.ix_(free, free)], np.asarray(load)[free])
        return q


def _rig_state_names(spec, outputs):
    if spec is None:
        return ()
    lag = [f"lag_tau{j + 1}" for j, t in enumerate(spec.actuators.lag_s) if t > 0]
    filt = ([f"filter_{o}" for o in (outputs or ()) if o.startswith("strain")]
            if spec.sensors.strain_filter_s > 0 else [])
    filt += ([f"filter_{o}" for o in (outputs or ()) if o.startswith("accel")]
             if spec.sensors.accelerometer_filter_s > 0 else [])
    return tuple(lag + filt)


def _with_rig(plant, spec, outputs, D=None):
    """The plant with the rig's first-order states appended: each motor's torque lag
    (τ̇ = (u − τ)/T, the input now the command) and each strain and acceleration output's
    anti-alias filter (ẏ_f = (y − y_f)/T_f, the output now the filtered reading). Ideal rig: the
    plant unchanged. ``D``: the outputs' feedthrough from the torques (the accelerations'); the
    lag turns it into rows on the torque states, a filter into its own state's input; what is left
    is refused (the loop machinery carries no feedthrough)."""
    A, B, C = plant
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else D
    if spec is None:
        if np.any(D):
            raise SpecError("acceleration outputs need the arm's spec (its current loop or accelerometer filter)")
        return plant
    lags = spec.actuators.lag_s
    if any(t > 0 for t in lags):
        n, nu = A.shape[0], B.shape[1]
        on = [j for j in range(nu) if lags[j] > 0]
        m = len(on)
        A2 = np.zeros((n + m, n + m))
        A2[:n, :n] = A
        B2 = np.zeros((n + m, nu))
        for i, j in enumerate(on):
            A2[:n, n + i] = B[:, j]               # the lagged torque drives the arm
            A2[n + i, n + i] = -1.0 / lags[j]
            B2[n + i, j] = 1.0 / lags[j]
        for j in range(nu):
            if lags[j] <= 0:
                B2[:n, j] = B[:, j]
        C2 = np.hstack([C, np.zeros((C.shape[0], m))])
        for i, j in enumerate(on):                # a feedthrough of the lagged torque: now its state
            C2[:, n + i] = D[:, j]
            D = D.copy()
            D[:, j] = 0.0
        A, B, C = A2, B2, C2
    for prefix, tf in (("strain", spec.sensors.strain_filter_s), ("accel", spec.sensors.accelerometer_filter_s)):
        rows = [i for i, o in enumerate(outputs) if o.startswith(prefix)]
        if not (tf > 0 and rows):
            continue
        n, m = A.shape[0], len(rows)
        A2 = np.zeros((n + m, n + m))
        A2[:n, :n] = A
        B2 = np.vstack([B, np.zeros((m, B.shape[1]))])
        C2 = np.hstack([C, np.zeros((C.shape[0], m))])
        for i, row in enumerate(rows):
            A2[n + i, :n] = C[row] / tf
            A2[n + i, n + i] = -1.0 / tf
            B2[n + i] = D[row] / tf
            C2[row] = 0.0
            C2[row, n + i] = 1.0
        D = D.copy()
        D[rows] = 0.0
        A, B, C = A2, B2, C2
    if np.any(D):
        bad = [o for o, d in zip(outputs, D) if np.any(d)]
        raise SpecError(f"outputs {bad}: an acceleration read straight from an ideal torque drive has a direct "
                        f"feedthrough; give the accelerometers an anti-alias filter ([sensors] "
                        f"accelerometer_filter_hz > 0) or the motors a current loop ([actuators] drive = \"current\")")
    return PlantMatrices(A, B, C)


class PlantMatrices(NamedTuple):
    """x' = A x + B u, y = C x (no feedthrough): the FEM state space as arrays."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray


def _names(prefix, elements):
    out = []
    for i in range(1, elements + 1):
        out += [f"{prefix}v{i}", f"{prefix}phi{i}"]
    return out


def link_fem(link: LinkSpec, elements: int = 10, hub_inertia_kg_m2: float = 0.0,
             tip_mass_kg: float = 0.0, clamped: bool = False) -> FemModel:
    """One link alone, turning about a pinned root: q = [θ, v1, φ1, …, vn, φn].

    With ``clamped=True`` the root rotation is removed (a cantilever). Used to check the element
    against beam theory and as a building block users can study on its own.

    Parameters
    ----------
    link : LinkSpec
    elements : int
        Cubic beam elements along the link.
    hub_inertia_kg_m2 : float
        A hub's inertia at the root (kg·m²).
    tip_mass_kg : float
        A point mass at the tip (kg).
    clamped : bool
        Remove the root rotation θ (a cantilever).

    Returns
    -------
    FemModel
        Input: the root torque (N·m).

    Examples
    --------
    A cantilever's first natural frequency against Euler–Bernoulli beam theory,
    1.8751² √(EI / (ρA L⁴)):

    >>> import math
    >>> from flexsim import link_fem, load_arm_spec
    >>> link = load_arm_spec().link1
    >>> w1 = link_fem(link, clamped=True).modes.omega_rad_s[0]
    >>> beam = 1.875104 ** 2 * math.sqrt(link.flexural_rigidity_n_m2 / (link.mass_per_length_kg_m * link.length_m ** 4))
    >>> bool(abs(w1 / beam - 1) < 1e-5)
    True
    """
    if elements < 1:
        raise SpecError(f"elements = {elements!r}: must be a whole number >= 1")
    nd = 2 * elements
    xs, ws, rows = _link_quadrature(link, elements)
    W = np.hstack([xs[:, None], rows])                      # normal velocity rows over [θ, d]
    M = link.mass_per_length_kg_m * (W.T * ws) @ W
    M[0, 0] += hub_inertia_kg_m2
    tip = np.zeros(nd + 1)
    tip[0], tip[nd - 1] = link.length_m, 1.0
    M += tip_mass_kg * np.outer(tip, tip)
    K = np.zeros((nd + 1, nd + 1))
    K[1:, 1:] = link_stiffness(link, elements)
    F = np.zeros((nd + 1, 1))
    F[0, 0] = 1.0
    names = ["theta"] + _names("", elements)
    v_tip = np.zeros(nd + 1)
    v_tip[nd - 1] = 1.0
    theta = np.zeros(nd + 1)
    theta[0] = 1.0
    rows_out = {"theta": theta, "v_tip": v_tip}
    nrigid = 1
    if clamped:
        keep = np.arange(1, nd + 1)
        M, K, F = M[np.ix_(keep, keep)], K[np.ix_(keep, keep)], F[keep]
        names = names[1:]
        rows_out = {"v_tip": v_tip[keep]}
        nrigid = 0
    return FemModel(M, np.zeros_like(M), K, F, rows_out, tuple(names), ("tau",), nrigid, (0.0,), elements)


def arm_fem(spec: ArmSpec, theta_rad=None, elements: int | None = None) -> FemModel:
    """Linearized FEM model of the two-link arm at rest at ``theta_rad`` = (θ1, θ2).

    Parameters
    ----------
    spec : ArmSpec
    theta_rad : pair of float, optional
        Configuration (default: the spec's initial angles). Only θ2 changes the model.
    elements : int, optional
        Elements per link (default: the spec's ``elements_per_link``).

    Returns
    -------
    FemModel
        With coordinates ordered as the paper's Eq. 1, inputs (tau1, tau2).

    Examples
    --------
    >>> import math
    >>> import flexsim as fx
    >>> fem = fx.arm_fem(fx.load_arm_spec())            # at the spec's (θ1, θ2) = (30°, 60°)
    >>> fem.ndof, [round(float(w) / (2 * math.pi), 2) for w in fem.modes.omega_rad_s[:2]]   # modes 1, 2 (Hz)
    (42, [39.72, 45.36])
    """
    n, theta = _fem_arguments(spec, theta_rad, elements)
    nd = 2 * n
    ndof = 2 * (nd + 1)
    i_th1, i_th2 = 0, nd + 1
    d1 = np.arange(1, nd + 1)                 # link 1 nodal DOFs
    d2 = np.arange(nd + 2, ndof)              # link 2 nodal DOFs

    def unit(i):
        r = np.zeros(ndof)
        r[i] = 1.0
        return r

    # Elbow: speed a along link 1's normal n1 (rows over q̇ of the linearized kinematics).
    a = spec.link1.length_m * unit(i_th1) + unit(d1[-2])
    M = _mass_matrix(spec, n, float(np.cos(theta[1])), a, unit, (i_th1, i_th2, d1, d2))

    K = np.zeros((ndof, ndof))
    K[np.ix_(d1, d1)] = link_stiffness(spec.link1, n)
    K[np.ix_(d2, d2)] = link_stiffness(spec.link2, n)
    # Both motors do work on their joint coordinate alone: τ2's reaction acts on link 1's tip
    # frame, which is exactly what makes θ2 (relative to that frame) its work-conjugate.
    F = np.zeros((ndof, 2))
    F[i_th1, 0] = 1.0
    F[i_th2, 1] = 1.0

    names = ["theta1"] + _names("l1_", n) + ["theta2"] + _names("l2_", n)
    rows = _output_rows(spec, theta, n, ndof, i_th1, i_th2, d1, d2, a, unit)
    D = spec.stiffness_damping_s * K
    model = FemModel(M, D, K, F, rows, tuple(names), ("tau1", "tau2"), 2, theta, n, spec)
    if spec.modal_damping_ratio > 0:
        m = model.modes
        Mphi = M @ m.shapes
        D = D + Mphi @ np.diag(2 * spec.modal_damping_ratio * m.omega_rad_s) @ Mphi.T
        model = FemModel(M, 0.5 * (D + D.T), K, F, rows, tuple(names), ("tau1", "tau2"), 2, theta, n, spec)
    joint = spec.actuators.joint_damping_nms_rad
    if any(joint):                       # viscous friction and back-EMF act on the joint coordinates
        D = model.D.copy()
        D[i_th1, i_th1] += joint[0]
        D[i_th2, i_th2] += joint[1]
        model = FemModel(M, D, K, F, rows, tuple(names), ("tau1", "tau2"), 2, theta, n, spec)
    return model


def _fem_arguments(spec, theta_rad, elements):
    """(elements per link, (θ1, θ2)) checked: a whole number ≥ 1 and two finite angles."""
    n = spec.elements_per_link if elements is None else elements
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SpecError(f"elements = {n!r}: must be a whole number >= 1")
    theta = tuple(float(t) for t in (spec.initial_angles_rad if theta_rad is None else theta_rad))
    if len(theta) != 2 or not all(np.isfinite(theta)):
        raise SpecError(f"theta = {theta_rad!r}: must be two finite angles in radians")
    return int(n), theta


def _mass_matrix(spec, n, c2, a, unit, dofs):
    """The consistent mass matrix: both links by quadrature of their kinetic energy, the hub,
    the rotors, the elbow motor and the payload (c2 = cos θ2, a the elbow's velocity row)."""
    i_th1, i_th2, d1, d2 = dofs
    # Link 1, point x: (x θ̇1 + v̇1(x)) along link 1's normal n1.
    x1, w1, r1 = _link_quadrature(spec.link1, n)
    V1 = np.zeros((len(x1), a.size))
    V1[:, i_th1] = x1
    V1[:, d1] = r1
    # Link 2 root frame rate α̇2 = θ̇1 + φ̇1(L1) + θ̇2; point x: a·n1 + b(x)·n2 with
    # b = x α̇2 + v̇2(x); n1·n2 = cos θ2.
    alpha2 = unit(i_th1) + unit(d1[-1]) + unit(i_th2)
    x2, w2, r2 = _link_quadrature(spec.link2, n)
    Bx = np.outer(x2, alpha2)
    Bx[:, d2] += r2
    b_tip = spec.link2.length_m * alpha2 + unit(d2[-2])
    alpha_tip = alpha2 + unit(d2[-1])

    def point_mass(m, b):
        """Mass m moving with a·n1 + b·n2: |v|² = a² + 2ab cos θ2 + b²."""
        return m * (np.outer(a, a) + c2 * (np.outer(a, b) + np.outer(b, a)) + np.outer(b, b))

    mu1, mu2 = spec.link1.mass_per_length_kg_m, spec.link2.mass_per_length_kg_m
    M = mu1 * (V1.T * w1) @ V1
    B_int = w2 @ Bx
    M += mu2 * (spec.link2.length_m * np.outer(a, a) + c2 * (np.outer(a, B_int) + np.outer(B_int, a))
                + (Bx.T * w2) @ Bx)
    M += spec.hub_inertia_kg_m2 * np.outer(unit(i_th1), unit(i_th1))
    M += spec.shoulder_armature_kg_m2 * np.outer(unit(i_th1), unit(i_th1))
    M += spec.elbow_armature_kg_m2 * np.outer(unit(i_th2), unit(i_th2))
    M += spec.elbow_motor_mass_kg * np.outer(a, a)
    housing = unit(i_th1) + unit(d1[-1])
    M += spec.elbow_motor_inertia_kg_m2 * np.outer(housing, housing)
    M += point_mass(spec.payload_mass_kg, b_tip)
    M += spec.payload_inertia_kg_m2 * np.outer(alpha_tip, alpha_tip)
    return 0.5 * (M + M.T)


def _output_rows(spec, theta, n, ndof, i_th1, i_th2, d1, d2, a, unit):
    rows = {"theta1": unit(i_th1), "theta2": unit(i_th2), "v_tip": unit(d2[-2]), "v_tip1": unit(d1[-2])}
    # Tip displacement δ = a·n1 + (L2 α2 + v2(L2))·n2, in world axes.
    alpha2 = unit(i_th1) + unit(d1[-1]) + unit(i_th2)
    b_tip = spec.link2.length_m * alpha2 + unit(d2[-2])
    g1, g2 = theta[0], theta[0] + theta[1]
    n1, n2 = np.array([-np.sin(g1), np.cos(g1)]), np.array([-np.sin(g2), np.cos(g2)])
    rows["tip_x"] = a * n1[0] + b_tip * n2[0]
    rows["tip_y"] = a * n1[1] + b_tip * n2[1]
    rows["lateral_tip1"] = a.copy()                    # the tip displacements along the links' normals
    rows["lateral_tip2"] = np.cos(theta[1]) * a + b_tip
    for k, (link, dofs) in enumerate(((spec.link1, d1), (spec.link2, d2)), start=1):
        le = link.length_m / n
        _, _, d2N = hermite(0.0, le)
        r = np.zeros(ndof)
        r[dofs[:2]] = 0.5 * link.thickness_m * d2N[0, 2:]
        gain = spec.sensors.strain_gain[k - 1]
        rows[f"strain_root{k}"] = r if gain == 1.0 else gain * r          # what the gauge reads
    return rows


def arm_shape(spec: ArmSpec, q, elements: int | None = None, points_per_element: int = 4):
    """Planar shape of the arm for a full coordinate vector q, by the exact (nonlinear) kinematics.

    Parameters
    ----------
    q : array_like, shape (ndof,) or (samples, ndof)
        Absolute coordinates in the order of Eq. 1 (joint angles in radians, deflections in m).

    Returns
    -------
    ndarray, shape (2, npoints, 2) or (samples, 2, npoints, 2)
        x, y of points along link 1 and link 2 (root to tip).
    """
    n = spec.elements_per_link if elements is None else elements
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    nd = 2 * n
    xi = np.linspace(0.0, 1.0, points_per_element + 1)[:-1]
    out = []
    for qs in q:
        th1, dof1, th2, dof2 = qs[0], qs[1:nd + 1], qs[nd + 1], qs[nd + 2:]
        pts1, v1L, s1L = _link_points(spec.link1, n, dof1, xi)
        e1 = np.array([np.cos(th1), np.sin(th1)])
        R1 = _rotate(pts1, th1)
        root2 = spec.link1.length_m * e1 + v1L * np.array([-e1[1], e1[0]])
        pts2, _, _ = _link_points(spec.link2, n, dof2, xi)
        R2 = root2 + _rotate(pts2, th1 + s1L + th2)
        out.append(np.stack([R1, R2]))
    out = np.array(out)
    return out[0] if single else out


def _link_points(link, n, dofs, xi):
    le = link.length_m / n
    N, dN, _ = hermite(xi, le)
    full = np.concatenate([[0.0, 0.0], dofs])
    xs, vs = [], []
    for e in range(n):
        xs.append((e + xi) * le)
        vs.append(N @ full[2 * e:2 * e + 4])
    xs.append([link.length_m])
    vs.append([full[-2]])
    return np.column_stack([np.concatenate(xs), np.concatenate(vs)]), full[-2], full[-1]


def _rotate(pts, angle):
    c, s = np.cos(angle), np.sin(angle)
    return pts @ np.array([[c, s], [-s, c]])
