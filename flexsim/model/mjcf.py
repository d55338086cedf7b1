"""MJCF (MuJoCo) model of the flexible arm, generated from the same :class:`~flexsim.model.spec.ArmSpec`.

Each link is laid out as the rigid finite element method does: it is cut into ``n`` segments of
length ℓ = L/n, a spring hinge of stiffness k = EI/ℓ sits at the middle of each segment, and the
rigid pieces between hinges are boxes of the true cross-section and density — half-length pieces
at both ends, full-length ones between. The first piece of each link is rigid with its joint
(the clamped-hub frame of the FEM model), and the elbow hinge rides on link 1's last piece, so the
elbow angle is measured from link 1's tip tangent exactly as θ2 is in the FEM model.

Stiffness-proportional damping D = βK becomes hinge damping β·k. The shoulder hub inertia and the
motors' reflected rotor inertias become joint ``armature`` (they turn with the joint coordinate
alone); the elbow-motor housing and the payload are child bodies at the link tips.

Names a user can rely on (see :class:`~flexsim.model.mujoco_arm.MujocoArm`):

- joints ``shoulder``, ``elbow``; flexible hinges ``link{k}_h{i}`` (i = 1…n)
- bodies ``link{k}_p{i}`` (i = 0…n, root piece to tip piece)
- sites ``link{k}_s{i}`` at the root (0), at every hinge (1…n) and at the tip (n+1)
- actuators ``tau1``, ``tau2`` (torque motors, N·m); keyframe ``initial`` (the spec's angles)
- sensors ``theta1``, ``theta2`` (joint angles), ``v_tip`` (link 2's tip position in link 2's
  root frame: its y is the FEM's v_tip), ``shape_{k}_{i}`` (site positions), and where the spec's
  ``[sensors] accelerometers`` put one, ``accel_tip{k}`` (MuJoCo's accelerometer at link k's tip
  site, in the tip piece's frame: its y is the lateral acceleration, gravity's part included)

:func:`build_mjcf` is pure: the same spec and options always give the same text.
"""

from __future__ import annotations

import math
from pathlib import Path

from flexsim.errors import SpecError
from flexsim.model.spec import ArmSpec

__all__ = ["build_mjcf", "INTEGRATORS", "DEFAULT_TIMESTEP_MARGIN"]

#: MuJoCo integrators accepted by :func:`build_mjcf`. `implicit` is not offered: with the hinge
#: modes strongly excited it gained energy ×8.7 in 2 s at the automatic timestep (measured in
#: issue 10); it is withdrawn rather than given a timestep rule of its own, which nobody has derived.
#: ``discrete`` (implicit in position, MuJoCo 4) stays stable at 1 ms steps but adds numerical damping
#: ζ ≈ hω/2 to every mode: it is the fast path of ``flexsim evaluate --fast`` (closed-loop statistics,
#: its error measured and printed), never a model for free vibration or ``compare``.
INTEGRATORS = ("implicitfast", "Euler", "RK4", "discrete")

#: Fraction of the explicit stability limit 2/ω_max used when the timestep is chosen automatically.
DEFAULT_TIMESTEP_MARGIN = 0.5

_COLORS = ("0.20 0.45 0.80 1", "0.95 0.55 0.15 1")


def _f(x):
    """Shortest round-trip text for a float, so generated files are stable and exact."""
    return repr(float(x)) if x != int(x) or abs(x) >= 1e15 else f"{int(x)}"


def _vec(*xs):
    return " ".join(_f(x) for x in xs)


#: The smallest automatic timestep (s): 5e5 steps per simulated second. A spec that needs less is
#: almost surely a unit slip, and would run for hours without a word.
MIN_AUTO_TIMESTEP_S = 2e-6


def _check_options(segments, timestep_s, integrator):
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise SpecError(f"segments = {segments!r}: must be a whole number >= 1 (default 10)")
    if timestep_s is not None and not (isinstance(timestep_s, (int, float)) and timestep_s > 0
                                       and math.isfinite(timestep_s)):
        raise SpecError(f"timestep_s = {timestep_s!r}: must be a positive number of seconds, "
                        f"or None to choose it from the highest mode")
    if integrator not in INTEGRATORS:
        raise SpecError(f"integrator = {integrator!r}: must be one of {', '.join(INTEGRATORS)}")


def _link_xml(spec: ArmSpec, k: int, n: int, inner: str, indent: str, root_x: float = 0.0,
              timestep_s: float = 1e-4) -> str:
    """Nested bodies of link k (1 or 2), rooted at x = root_x in the parent; ``inner`` is placed
    inside its tip piece."""
    link = spec.links[k - 1]
    le = link.length_m / n
    ki = link.flexural_rigidity_n_m2 / le
    damping = spec.stiffness_damping_s * ki
    h, w = link.thickness_m, link.width_m
    rgba = _COLORS[k - 1]
    lengths = [le / 2] + [le] * (n - 1) + [le / 2]
    # Build from the tip inwards so each piece can wrap the next.
    body = inner
    for i in range(n, -1, -1):
        piece = lengths[i]
        pad = indent + "  " * (i + 1)
        lines = []
        if i > 0:
            lines.append(f'{pad}  <joint name="link{k}_h{i}" class="flex_hinge" stiffness="{_f(ki)}" '
                         f'damping="{_f(damping)}"/>')
        lines.append(f'{pad}  <geom name="link{k}_g{i}" type="box" size="{_vec(piece / 2, h / 2, w / 2)}" '
                     f'pos="{_vec(piece / 2, 0, 0)}" density="{_f(link.density_kg_m3)}" rgba="{rgba}"/>')
        lines.append(f'{pad}  <site name="link{k}_s{i}" pos="0 0 0" class="node"/>')
        if i == n:
            lines.append(f'{pad}  <site name="link{k}_s{n + 1}" pos="{_vec(piece, 0, 0)}" class="node"/>')
        if body:
            lines.append(body)
        pos = root_x if i == 0 else lengths[i - 1]
        head = f'{pad}<body name="link{k}_p{i}" pos="{_vec(pos, 0, 0)}">'
        if i == 0:
            joint = "shoulder" if k == 1 else "elbow"
            if spec.actuators.backlash_rad[k - 1] > 0:     # the rotor, its friction on a body of its own
                armature, friction = (spec.hub_inertia_kg_m2 if k == 1 else 0.0), ""
            else:
                armature = (spec.hub_inertia_kg_m2 + spec.shoulder_armature_kg_m2 if k == 1
                            else spec.elbow_armature_kg_m2)
                friction = _friction(spec, k - 1, timestep_s)
            lines.insert(0, f'{pad}  <joint name="{joint}" class="motor_joint" armature="{_f(armature)}"'
                            f'{friction}/>')
        body = "\n".join([head] + lines + [f"{pad}</body>"])
    return body


def _friction(spec, j, timestep_s):
    """Joint j's friction attributes: viscous friction and back-EMF as ``damping``, Coulomb
    friction as ``frictionloss`` (nothing for the ideal rig, whose text is unchanged).

    MuJoCo's friction constraint is soft: with its default softness (time constant 0.02 s) a
    joint under 0.8 of its breakaway torque crept 0.028 rad in 0.2 s (measured on this arm). The
    time constant is set to two timesteps, the stiffest MuJoCo integrates, and the impedance to
    0.999: the same joint then creeps 3e-6 rad — stiction."""
    a = spec.actuators
    out = ""
    if a.joint_damping_nms_rad[j]:
        out += f' damping="{_f(a.joint_damping_nms_rad[j])}"'
    if a.coulomb_nm[j]:
        out += (f' frictionloss="{_f(a.coulomb_nm[j])}" solreffriction="{_f(2 * timestep_s)} 1" '
                f'solimpfriction="0.999 0.9999 0.001"')
    return out


#: The joints' motor-side names where a gear has play (:func:`_rotor_body`).
ROTOR_JOINTS = ("shoulder_rotor", "elbow_rotor")


def _rotor_body(spec, j, pos_x, pad, timestep_s):
    """Joint j's motor rotor where its gear has play: a body on the joint axis whose hinge carries
    the rotor's reflected inertia (``armature``) and the friction; the actuator drives it and the
    encoder reads it; :func:`_backlash_tendons` couples it to the link. Its own mass is nothing
    physically (MuJoCo needs one)."""
    if not spec.actuators.backlash_rad[j] > 0:
        return ""
    armature = spec.shoulder_armature_kg_m2 if j == 0 else spec.elbow_armature_kg_m2
    if not armature > 0:
        raise SpecError(f"actuators.backlash_rad = {list(spec.actuators.backlash_rad)!r}: the "
                        f"{('shoulder', 'elbow')[j]}'s play needs its rotor inertia, "
                        f"inertia.{('shoulder', 'elbow')[j]}_armature_kg_m2 > 0")
    name = ("shoulder", "elbow")[j]
    return (f'{pad}<body name="{name}_rotor" pos="{_vec(pos_x, 0, 0)}">\n'
            f'{pad}  <joint name="{ROTOR_JOINTS[j]}" class="motor_joint" armature="{_f(armature)}"'
            f'{_friction(spec, j, timestep_s)}/>\n'
            f'{pad}  <inertial pos="0 0 0" mass="1e-09" diaginertia="1e-12 1e-12 1e-12"/>\n'
            f'{pad}</body>')


def _backlash_tendons(spec, timestep_s):
    """The play of each gear with some: a fixed tendon q_link − q_rotor limited to ±play/2, its
    limit as stiff as MuJoCo integrates (a time constant of two timesteps, the friction's)."""
    lines = []
    for j, joint in enumerate(("shoulder", "elbow")):
        b = spec.actuators.backlash_rad[j]
        if b > 0:
            lines += [f'    <fixed name="backlash{j + 1}" limited="true" range="{_vec(-b / 2, b / 2)}" '
                      f'solreflimit="{_f(2 * timestep_s)} 1" solimplimit="0.999 0.9999 0.001">',
                      f'      <joint joint="{joint}" coef="1"/>',
                      f'      <joint joint="{ROTOR_JOINTS[j]}" coef="-1"/>',
                      '    </fixed>']
    return "\n".join(["  <tendon>", *lines, "  </tendon>\n"]) if lines else ""


def _actuators(spec):
    """The motors: torque sources, or with a current loop a first-order lag of its time constant
    (``filterexact``: the activation τ̇ = (ctrl − τ)/T, integrated exactly each step)."""
    lines = []
    for j, (name, joint) in enumerate((("tau1", "shoulder"), ("tau2", "elbow"))):
        if spec.actuators.backlash_rad[j] > 0:
            joint = ROTOR_JOINTS[j]
        lag = spec.actuators.lag_s[j]
        if lag > 0:
            lines.append(f'    <general name="{name}" joint="{joint}" dyntype="filterexact" dynprm="{_f(lag)}" '
                         f'gaintype="fixed" gainprm="1" biastype="none"/>')
        else:
            lines.append(f'    <motor name="{name}" joint="{joint}" gear="1"/>')
    return "\n".join(lines)


def quoteattr(text):
    """``text`` as a double-quoted XML attribute value (what ``xml.sax.saxutils.quoteattr`` does for
    names; that module pulls in urllib and http, 30 ms of every run's start-up)."""
    text = str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    return '"' + text.replace("\n", "&#10;").replace("\r", "&#13;").replace("\t", "&#9;") + '"'


def _point_body(name, pos_x, mass, inertia, pad):
    if mass == 0 and inertia == 0:
        return ""
    # MuJoCo needs a positive mass for a body with inertia; 1e-9 kg is nothing physically.
    m = max(mass, 1e-9)
    i = max(inertia, 1e-15)
    return (f'{pad}<body name="{name}" pos="{_vec(pos_x, 0, 0)}">\n'
            f'{pad}  <inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{_vec(i, i, i)}"/>\n'
            f'{pad}</body>')


def build_mjcf(spec: ArmSpec, segments: int | None = None, timestep_s: float | None = None,
               integrator: str = "implicitfast", timestep_margin: float = DEFAULT_TIMESTEP_MARGIN) -> str:
    """MJCF text of the arm.

    Parameters
    ----------
    spec : ArmSpec
    segments : int, optional
        Segments (spring hinges) per link; default the spec's ``segments_per_link``.
    timestep_s : float, optional
        Physics timestep. By default it is ``timestep_margin · 2/ω_max`` with ω_max the highest
        natural frequency of this very chain at the spec's angles (:mod:`flexsim.model.chain`, from the
        spec alone; equal to MuJoCo's own linearization of the chain, tested): the
        springs are integrated explicitly by every integrator but RK4, and need h < 2/ω_max.
    integrator : {'implicitfast', 'Euler', 'RK4', 'discrete'}
        ``implicitfast`` (default) treats the hinge damping implicitly and costs no more than
        Euler. ``discrete`` is implicit in position too (stable at large steps, numerically
        damped): for closed-loop statistics only, see :data:`INTEGRATORS`.
    timestep_margin : float
        The automatic timestep's fraction of the explicit stability limit 2/ω_max, in (0, 1].

    Returns
    -------
    str
        The MJCF document.

    Examples
    --------
    >>> import mujoco
    >>> import flexsim as fx
    >>> model = mujoco.MjModel.from_xml_string(fx.build_mjcf(fx.load_arm_spec(), segments=4))
    >>> model.nv                     # per link its joint and 4 spring hinges
    10
    """
    n = spec.segments_per_link if segments is None else segments
    _check_options(n, timestep_s, integrator)
    if timestep_s is None:
        if not 0 < timestep_margin <= 1:
            raise SpecError(f"timestep_margin = {timestep_margin!r}: must be in (0, 1]")
        from flexsim.model.chain import chain_max_omega_rad_s

        omega_max = chain_max_omega_rad_s(spec, n)
        timestep_s = float(f"{timestep_margin * 2.0 / omega_max:.3g}")
        if timestep_s < MIN_AUTO_TIMESTEP_S:
            fewer = next((k for k in range(n - 1, 1, -1)
                          if timestep_margin * 2.0 / chain_max_omega_rad_s(spec, k) >= MIN_AUTO_TIMESTEP_S), None)
            if fewer is not None:             # the segment count, not the spec, asks for the tiny step
                raise SpecError(
                    f"{n} segments per link: the chain's highest mode ({omega_max:.3g} rad/s) needs a timestep of "
                    f"{timestep_s:.3g} s, {1 / timestep_s:.3g} steps per simulated second (at most "
                    f"{1 / MIN_AUTO_TIMESTEP_S:.3g}); this arm takes at most {fewer} segments per link with an "
                    f"automatic timestep (or give the timestep yourself)")
            raise SpecError(
                f"the chain's highest mode ({omega_max:.3g} rad/s with {n} segments per link) needs a timestep of "
                f"{timestep_s:.3g} s, {1 / timestep_s:.3g} steps per simulated second (at most "
                f"{1 / MIN_AUTO_TIMESTEP_S:.3g}); the links' stiffness (youngs_modulus_pa, thickness_m) is far "
                f"above their mass (mass_per_length_kg_m): check their units, or use fewer segments")
    return _document(spec, n, timestep_s, integrator)


def _document(spec, n, timestep_s, integrator):
    L1, L2 = spec.link1.length_m, spec.link2.length_m
    le1, le2 = L1 / n, L2 / n
    tip2 = "\n".join(x for x in [
        _point_body("payload", le2 / 2, spec.payload_mass_kg, spec.payload_inertia_kg_m2,
                    "  " * (n + 6))] if x)
    link2 = _link_xml(spec, 2, n, tip2, "  " * (n + 4), root_x=le1 / 2, timestep_s=timestep_s)
    motor = _point_body("elbow_motor", le1 / 2, spec.elbow_motor_mass_kg, spec.elbow_motor_inertia_kg_m2,
                        "  " * (n + 4))
    rotor2 = _rotor_body(spec, 1, le1 / 2, "  " * (n + 4), timestep_s)
    inner1 = "\n".join(x for x in (motor, link2, rotor2) if x)
    link1 = _link_xml(spec, 1, n, inner1, "    ", timestep_s=timestep_s)
    rotor1 = _rotor_body(spec, 0, 0.0, "    ", timestep_s)
    if rotor1:
        link1 = link1 + "\n" + rotor1
    gravity = "0 -9.81 0" if spec.gravity else "0 0 0"
    accelerometers = "".join(f'\n    <accelerometer name="accel_tip{k}" site="link{k}_s{n + 1}"/>'
                             for k, on in enumerate(spec.sensors.accelerometers, start=1) if on)
    shape_sensors = "\n".join(
        f'    <framepos name="shape_{k}_{i}" objtype="site" objname="link{k}_s{i}"/>'
        for k in (1, 2) for i in range(n + 2))
    nq = 2 * (n + 1)
    qpos = [0.0] * nq
    qpos[0], qpos[n + 1] = spec.initial_angles_rad
    # the rotors follow in body order (the elbow's inside link 1, the shoulder's last), at their joints' angles
    qpos += [spec.initial_angles_rad[j] for j in (1, 0) if spec.actuators.backlash_rad[j] > 0]
    reach = L1 + L2
    return f"""<!-- Generated by flexsim.model.mjcf.build_mjcf from {quoteattr(Path(spec.source).name if spec.source else spec.name)}: do not edit by hand.
     {n} segments per link, rigid-finite-element layout (half pieces at both ends, k = EI/l),
     timestep {timestep_s} s ({integrator}). Rebuild with: flexsim model build -->
<mujoco model={quoteattr(spec.name)}>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep_s)}" integrator="{integrator}" gravity="{gravity}">
    <flag contact="disable" energy="enable"/>
  </option>
  <size memory="1M"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0"/>
    <site size="{_f(0.004)}" rgba="0.1 0.1 0.1 1"/>
    <default class="motor_joint">
      <joint type="hinge" axis="0 0 1"/>
    </default>
    <default class="flex_hinge">
      <joint type="hinge" axis="0 0 1"/>
    </default>
    <default class="node">
      <site type="sphere"/>
    </default>
  </default>
  <worldbody>
    <light name="top" pos="0 0 2" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="{_vec(0.2, 0.2, 1.5)}" xyaxes="1 0 0 0 1 0"/>
    <geom name="table" type="plane" size="{_vec(reach * 1.2, reach * 1.2, 0.01)}" pos="0 0 -0.02" rgba="0.9 0.9 0.9 1"/>
    <geom name="hub" type="cylinder" size="{_vec(0.012, 0.015)}" pos="0 0 0" rgba="0.3 0.3 0.3 1"/>
{link1}
  </worldbody>
{_backlash_tendons(spec, timestep_s)}  <actuator>
{_actuators(spec)}
  </actuator>
  <sensor>
    <jointpos name="theta1" joint="shoulder"/>
    <jointpos name="theta2" joint="elbow"/>
    <framepos name="v_tip" objtype="site" objname="link2_s{n + 1}" reftype="body" refname="link2_p0"/>
{shape_sensors}{accelerometers}
  </sensor>
  <keyframe>
    <key name="initial" qpos="{_vec(*qpos)}"/>
  </keyframe>
</mujoco>
"""
