"""The MJCF chain's linearization from the spec alone (numpy only): mass and stiffness matrices of
the hinged rigid segments that :func:`flexsim.model.mjcf.build_mjcf` writes, at the spec's joint angles,
the links straight. It gives the automatic timestep rule its highest mode without building a
MuJoCo model (the generator does not import the simulator); tests hold it to MuJoCo's own
linearization (``mj_fullM`` and central differences of its forces).

The chain, as the MJCF has it: per link, ``n + 1`` box pieces (half pieces at both ends, lengths
l/2, l, …, l, l/2 with l = L/n), each a body whose frame sits at its inner end, the box along +x
(mass ρ·length·h·w, in-plane inertia m(length² + h²)/12 about its centre); a hinge of stiffness
EI/l at the inner end of every piece but the first, whose joint is the motor's (armature on
the diagonal); the elbow motor at link 1's tip, link 2 rooted there; the payload at link 2's tip.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["chain_matrices", "chain_max_omega_rad_s"]


def _bodies(spec, n, theta_rad):
    """Bodies in chain order: (index of the joint they hang from, mass, in-plane inertia about the
    centre of mass, centre of mass in that joint's frame along x) and the joints: (index of the
    parent joint, offset along the parent's x, stiffness, armature, angle)."""
    joints, bodies = [], []
    parent, offset = -1, 0.0
    for k, link in enumerate(spec.links):
        le = link.length_m / n
        pieces = [le / 2] + [le] * (n - 1) + [le / 2]
        for i, piece in enumerate(pieces):
            if i == 0:
                armature = spec.hub_inertia_kg_m2 + spec.shoulder_armature_kg_m2 if k == 0 else spec.elbow_armature_kg_m2
                joints.append((parent, offset, 0.0, armature, theta_rad[k]))
            else:
                joints.append((parent, offset, link.flexural_rigidity_n_m2 / le, 0.0, 0.0))
            j = len(joints) - 1
            m = link.density_kg_m3 * piece * link.thickness_m * link.width_m
            bodies.append((j, m, m * (piece**2 + link.thickness_m**2) / 12.0, piece / 2))
            parent, offset = j, piece
        tip = (spec.elbow_motor_mass_kg, spec.elbow_motor_inertia_kg_m2) if k == 0 else \
            (spec.payload_mass_kg, spec.payload_inertia_kg_m2)
        if tip != (0, 0):                        # a point body (MuJoCo needs a positive mass)
            bodies.append((parent, max(tip[0], 1e-9), max(tip[1], 1e-15), offset))
    return joints, bodies


def chain_matrices(spec, segments=None, theta_rad=None):
    """(M, K): the chain's mass matrix and stiffness matrix (hinge springs and, if the spec has
    gravity, its in-plane potential) at rest at joint angles ``theta_rad`` (default the spec's),
    the links straight, in MuJoCo's dof order (shoulder, link 1's hinges, elbow, link 2's)."""
    n = spec.segments_per_link if segments is None else segments
    joints, bodies = _bodies(spec, n, spec.initial_angles_rad if theta_rad is None else theta_rad)
    nv = len(joints)
    origin, angle = np.zeros((nv, 2)), np.zeros(nv)
    for j, (p, off, _, _, a) in enumerate(joints):           # joint frames in the plane
        base, base_angle = (np.zeros(2), 0.0) if p < 0 else (origin[p], angle[p])
        origin[j] = base + off * np.array([math.cos(base_angle), math.sin(base_angle)])
        angle[j] = base_angle + a
    M = np.diag([arm for _, _, _, arm, _ in joints]).astype(float)
    K = np.diag([k for _, _, k, _, _ in joints]).astype(float)
    ancestors = [[] for _ in range(nv)]
    for j, (p, *_rest) in enumerate(joints):
        ancestors[j] = ancestors[p] + [j] if p >= 0 else [j]
    g = 9.81 if spec.gravity else 0.0
    for j, m, inertia, x in bodies:
        c = origin[j] + x * np.array([math.cos(angle[j]), math.sin(angle[j])])
        a = ancestors[j]
        r = c[None, :] - origin[a]                           # from each ancestor joint to the centre
        Jv = np.stack([-r[:, 1], r[:, 0]], axis=1)           # z × r
        idx = np.ix_(a, a)
        M[idx] += m * Jv @ Jv.T + inertia
        if g:                                                # ∂²(m g y)/∂qi∂qj = −m g (c − o_max(i,j))_y
            ry = r[:, 1]
            K[idx] += -m * g * ry[np.maximum.outer(np.arange(len(a)), np.arange(len(a)))]
    return M, K


def chain_max_omega_rad_s(spec, segments=None):
    """The chain's highest natural frequency (rad/s): K φ = ω² M φ through M = L Lᵀ."""
    M, K = chain_matrices(spec, segments)
    L_inv = np.linalg.inv(np.linalg.cholesky(M))
    return float(np.sqrt(max(np.linalg.eigvalsh(L_inv @ K @ L_inv.T).max(), 0.0)))
