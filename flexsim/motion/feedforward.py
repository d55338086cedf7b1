"""Feedforward torque from the arm's rigid inverse dynamics: τ_ff = M(θ) θ̈_r + c(θ, θ̇_r), the
torque that moves the rigid arm (links straight, the motors' rotors, the elbow motor and the
payload included) along the reference, so the feedback is left with the deflection.

The rigid arm's inertia is the MJCF chain's (:mod:`flexsim.model.chain`) restricted to the two joints;
for a planar two-link arm each entry is P + Q cos θ2 + R sin θ2, fitted exactly from three
configurations, so the Coriolis and centrifugal terms come from its derivative in closed form.
Tests hold τ_ff to MuJoCo's inverse dynamics (``mj_inverse``) of the same motion with the links
held straight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexsim.errors import SpecError

__all__ = ["RigidArmModel", "RigidFeedforward", "rigid_feedforward"]

#: Below this joint rate (rad/s) the Coulomb friction the feedforward cancels fades out (tanh).
FRICTION_SMOOTHING_RAD_S = 1e-3


@dataclass(frozen=True)
class RigidArmModel:
    """The rigid two-link arm's inertia M(θ2) = P + Q cos θ2 + R sin θ2 (2×2 each, kg·m²) and the
    gravity it feels (the spec's in-plane gravity, or none)."""

    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    gravity_joint_nm: object = field(default=None, repr=False)

    @classmethod
    def from_spec(cls, spec):
        from flexsim.model.chain import chain_matrices

        n = spec.segments_per_link
        joints = [0, n + 1]
        th1 = spec.initial_angles_rad[0]
        M = [chain_matrices(spec, n, (th1, a))[0][np.ix_(joints, joints)] for a in (0.0, math.pi / 2, math.pi)]
        P = (M[0] + M[2]) / 2
        Q = (M[0] - M[2]) / 2
        R = M[1] - P
        if spec.gravity:
            raise SpecError("rigid feedforward with in-plane gravity is not built: the arm specs of flexsim have "
                            "gravity = false (the arm moves in the horizontal plane)")
        return cls(P, Q, R)

    def inertia(self, theta2):
        theta2 = np.asarray(theta2, float)[..., None, None]
        return self.P + self.Q * np.cos(theta2) + self.R * np.sin(theta2)

    def torque(self, theta, theta_dot, theta_ddot):
        """Joint torques (…, 2) that move the rigid arm with these angles, rates and accelerations:
        M q̈ + Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q."""
        theta, qd, qdd = (np.atleast_2d(np.asarray(x, float)) for x in (theta, theta_dot, theta_ddot))
        th2 = theta[:, 1]
        M = self.inertia(th2)
        dM = -self.Q * np.sin(th2)[:, None, None] + self.R * np.cos(th2)[:, None, None]      # ∂M/∂θ2
        tau = np.einsum("kij,kj->ki", M, qdd) + qd[:, 1:2] * np.einsum("kij,kj->ki", dM, qd)
        tau[:, 1] -= 0.5 * np.einsum("ki,kij,kj->k", qd, dM, qd)
        return tau


@dataclass(frozen=True)
class RigidFeedforward:
    """τ_ff(t) for a reference (anything with ``derivatives(t)``) on an arm spec's rigid model.

    Attributes
    ----------
    spec : ArmSpec
        The arm the feedforward is designed for (in an evaluation: the nominal arm with the case's
        payload, which the robot knows; not the case's unknown stiffness or motor spread).
    reference : Reference or ShapedReference
    """

    spec: object
    reference: object
    kind: str = "rigid"

    def __call__(self, t):
        model = RigidArmModel.from_spec(self.spec)
        r, v, a = self.reference.derivatives(np.asarray(t, float))
        tau = model.torque(r, v, a)
        act = getattr(self.spec, "actuators", None)
        if act is not None and (any(act.coulomb_nm) or any(act.joint_damping_nms_rad)):
            # the joints' own friction along the reference: viscous (with back-EMF) and Coulomb,
            # its sign smoothed over FRICTION_SMOOTHING_RAD_S so it starts and stops with the move
            tau = tau + np.asarray(act.joint_damping_nms_rad) * v + np.asarray(act.coulomb_nm) * np.tanh(
                v / FRICTION_SMOOTHING_RAD_S)
        return tau

    def to_dict(self):
        return {"kind": self.kind, "model": "rigid inverse dynamics (links straight)",
                "arm": getattr(self.spec, "name", None), "payload_kg": float(self.spec.payload_mass_kg)}


def rigid_feedforward(spec, reference):
    """The ``rigid`` feedforward (:mod:`flexsim.motion_kinds`): :class:`RigidFeedforward` of
    ``reference`` on ``spec``'s rigid arm, or None for a step (it has no θ̈ to feed)."""
    base = getattr(reference, "base", reference)              # a shaped reference's own profile
    return None if base.profile == "step" else RigidFeedforward(spec, reference)
