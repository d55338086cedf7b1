"""Arm specification: the one source of physical truth for the FEM and the MuJoCo models.

An :class:`ArmSpec` is a frozen dataclass in SI units, loaded from TOML by :func:`load_arm_spec`
(see ``models/two_link.toml`` for every key, documented). Validation happens once, here: a spec
that exists is physically possible, so the model builders never check it again.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from flexsim.errors import SpecError
from flexsim.resources import MODELS_DIR
from flexsim.model.rig import ACTUATOR_KEYS, SENSOR_KEYS, ActuatorSpec, SensorSpec, actuators_from_dict, sensors_from_dict

__all__ = ["LinkSpec", "ArmSpec", "load_arm_spec", "arm_spec_from_dict", "arm_spec_as_dict", "DEFAULT_ARM_SPEC_PATH",
           "DAMPED_ARM_SPEC_PATH", "MOTORS_ARM_SPEC_PATH"]

DEFAULT_ARM_SPEC_PATH = MODELS_DIR / "two_link.toml"
#: The paper's arm with light structural damping: the default of the closed-loop commands.
DAMPED_ARM_SPEC_PATH = DEFAULT_ARM_SPEC_PATH.with_name("two_link_damped.toml")
#: The damped arm with motor rotor inertias: the arm the recommended design is made for.
MOTORS_ARM_SPEC_PATH = DEFAULT_ARM_SPEC_PATH.with_name("two_link_motors.toml")


@dataclass(frozen=True)
class LinkSpec:
    """One flexible link: a uniform Euler–Bernoulli beam of rectangular cross-section.

    The link bends in the arm's plane, about the axis along its width, so the thickness is the
    dimension that sets its flexural rigidity.
    """

    length_m: float
    thickness_m: float
    width_m: float
    mass_per_length_kg_m: float
    youngs_modulus_pa: float

    @property
    def area_moment_m4(self) -> float:
        """Second moment of area for in-plane bending, w h³ / 12."""
        return self.width_m * self.thickness_m**3 / 12.0

    @property
    def flexural_rigidity_n_m2(self) -> float:
        """EI, in N·m²."""
        return self.youngs_modulus_pa * self.area_moment_m4

    @property
    def density_kg_m3(self) -> float:
        """Material density implied by the mass per length and the cross-section."""
        return self.mass_per_length_kg_m / (self.width_m * self.thickness_m)

    @property
    def mass_kg(self) -> float:
        return self.mass_per_length_kg_m * self.length_m


@dataclass(frozen=True)
class ArmSpec:
    """A planar two-link flexible arm.

    Attributes
    ----------
    link1, link2 : LinkSpec
        Upper arm and forearm.
    initial_angles_rad : tuple of float
        (θ1, θ2) of the configuration the linear model is taken at; θ2 is relative to link 1's tip.
    hub_inertia_kg_m2 : float
        Rigid shoulder hub turning with θ1 (zero in the paper).
    elbow_motor_mass_kg, elbow_motor_inertia_kg_m2 : float
        Elbow motor carried at link 1's tip; its housing turns with link 1's tip slope.
    payload_mass_kg, payload_inertia_kg_m2 : float
        Payload at link 2's tip; it turns with link 2's tip slope.
    shoulder_armature_kg_m2, elbow_armature_kg_m2 : float
        Reflected rotor inertia of each motor, on the joint coordinate alone (MuJoCo's
        ``armature``).
    stiffness_damping_s : float
        β of the stiffness-proportional damping D = βK (mode i gets ζ = β ωᵢ / 2); MuJoCo hinge
        damping β·k realizes the same law.
    modal_damping_ratio : float
        Extra damping ratio given to every flexible mode of the FEM model (linear model only).
    elements_per_link : int
        Euler–Bernoulli elements per link in the FEM model.
    segments_per_link : int
        Rigid pieces per link in the MuJoCo model.
    gravity : bool
        Gravity along −y, in the plane of motion (a vertical arm); off in the paper. It acts on
        the MuJoCo model only: the FEM model is the horizontal-plane linearization.
    sensors : SensorSpec
        What the controller reads: encoder counts and noise, strain gauges' noise, offset and
        anti-alias filter, a sensor delay (:mod:`flexsim.model.rig`; ideal by default).
    actuators : ActuatorSpec
        What drives the joints: gear, torque constant and current limit, current-loop lag or
        voltage drive, viscous and Coulomb friction (:mod:`flexsim.model.rig`; ideal torque sources by
        default).
    name : str
    source : str or None
        The file it was read from (not part of equality).

    Examples
    --------
    >>> from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
    >>> spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    >>> spec.shoulder_armature_kg_m2
    0.0001
    """

    link1: LinkSpec
    link2: LinkSpec
    initial_angles_rad: tuple[float, float] = (math.pi / 6, math.pi / 3)
    hub_inertia_kg_m2: float = 0.0
    elbow_motor_mass_kg: float = 0.0
    elbow_motor_inertia_kg_m2: float = 0.0
    payload_mass_kg: float = 0.0
    payload_inertia_kg_m2: float = 0.0
    shoulder_armature_kg_m2: float = 0.0
    elbow_armature_kg_m2: float = 0.0
    stiffness_damping_s: float = 0.0
    modal_damping_ratio: float = 0.0
    elements_per_link: int = 10
    segments_per_link: int = 10
    gravity: bool = False
    sensors: SensorSpec = SensorSpec()
    actuators: ActuatorSpec = ActuatorSpec()
    name: str = "arm"
    source: str | None = field(default=None, compare=False)

    @property
    def links(self) -> tuple[LinkSpec, LinkSpec]:
        return (self.link1, self.link2)

    def replace(self, **changes) -> "ArmSpec":
        """A copy with some fields changed, validated like a freshly loaded spec."""
        return arm_spec_from_dict(arm_spec_as_dict(dataclasses.replace(self, **changes)), source=self.source)

    def variant(self, payload_kg, e_factor=1.0, hub_inertia_kg_m2=None, armature_factor=1.0,
                stiffness_damping_s=None) -> "ArmSpec":
        """The arm with its payload mass replaced and both links' Young's modulus scaled (a point
        of the robustness grid); optionally its hub inertia and stiffness damping replaced and both
        motors' armature scaled (the suite's parameter spread). The one definition of an arm variant.

        Parameters
        ----------
        payload_kg : float
            The payload mass at link 2's tip (kg).
        e_factor : float
            Both links' Young's modulus × this.
        hub_inertia_kg_m2 : float, optional
            The hub inertia (kg·m²), else the spec's.
        armature_factor : float
            Both motors' armature × this.
        stiffness_damping_s : float, optional
            The stiffness-proportional damping β (s), else the spec's.
        """
        links = {}
        for name in ("link1", "link2"):
            link = getattr(self, name)
            links[name] = type(link)(**{**link.__dict__, "youngs_modulus_pa": link.youngs_modulus_pa * e_factor})
        changes = dict(payload_mass_kg=payload_kg, **links)
        if hub_inertia_kg_m2 is not None:
            changes["hub_inertia_kg_m2"] = hub_inertia_kg_m2
        if stiffness_damping_s is not None:
            changes["stiffness_damping_s"] = stiffness_damping_s
        if armature_factor != 1.0:
            changes["shoulder_armature_kg_m2"] = self.shoulder_armature_kg_m2 * armature_factor
            changes["elbow_armature_kg_m2"] = self.elbow_armature_kg_m2 * armature_factor
        return self.replace(**changes)


# --- loading and validation -------------------------------------------------------------------

_LINK_KEYS = {f.name for f in dataclasses.fields(LinkSpec)}
#: The range a link field of a robot arm lies in (SI units), with the slip a value outside it
#: most likely is: the check that stops "1.5" (mm typed as m) from asking MuJoCo for a 1e-7 s step.
_LINK_RANGES = {"length_m": (0.01, 10.0, "metres (0.3 is 30 cm)"),
                "thickness_m": (1e-4, 0.2, "metres (0.0015 is 1.5 mm)"),
                "width_m": (1e-3, 0.5, "metres (0.03 is 3 cm)"),
                "mass_per_length_kg_m": (1e-3, 100.0, "kg per metre (0.2 is 2 g/cm)"),
                "youngs_modulus_pa": (1e7, 1e12, "pascals (113.8e9 is titanium's 113.8 GPa)")}
_INERTIA_KEYS = (
    "hub_inertia_kg_m2",
    "elbow_motor_mass_kg",
    "elbow_motor_inertia_kg_m2",
    "payload_mass_kg",
    "payload_inertia_kg_m2",
    "shoulder_armature_kg_m2",
    "elbow_armature_kg_m2",
)
_DAMPING_KEYS = ("stiffness_damping_s", "modal_damping_ratio")
_MODEL_KEYS = ("elements_per_link", "segments_per_link")
_SECTIONS = {
    "arm": ("name", "gravity", "initial_angles_rad"),
    "link1": tuple(sorted(_LINK_KEYS)),
    "link2": tuple(sorted(_LINK_KEYS)),
    "inertia": _INERTIA_KEYS,
    "damping": _DAMPING_KEYS,
    "discretization": _MODEL_KEYS,
    "sensors": SENSOR_KEYS,
    "actuators": ACTUATOR_KEYS,
}


def arm_spec_as_dict(spec: ArmSpec) -> dict:
    """The spec in the TOML layout (every key, the inverse of :func:`arm_spec_from_dict`).

    Parameters
    ----------
    spec : ArmSpec

    Returns
    -------
    dict
        Sections ``arm``, ``link1``, ``link2``, ``inertia``, ``damping``, ``discretization``, and
        ``sensors`` / ``actuators`` where they are not the ideal rig's.

    Examples
    --------
    >>> spec = load_arm_spec()
    >>> arm_spec_from_dict(arm_spec_as_dict(spec)) == spec.replace(source=None)
    True
    """
    return {
        "arm": {"name": spec.name, "gravity": spec.gravity,
                "initial_angles_rad": list(spec.initial_angles_rad)},
        "link1": dataclasses.asdict(spec.link1),
        "link2": dataclasses.asdict(spec.link2),
        "inertia": {k: getattr(spec, k) for k in _INERTIA_KEYS},
        "damping": {k: getattr(spec, k) for k in _DAMPING_KEYS},
        "discretization": {k: getattr(spec, k) for k in _MODEL_KEYS},
        **({} if spec.sensors.ideal else {"sensors": spec.sensors.to_dict()}),
        **({} if spec.actuators.ideal else {"actuators": spec.actuators.to_dict()}),
    }


def _suggest(key, allowed):
    import difflib

    close = difflib.get_close_matches(key, allowed, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _number(where, value, *, positive=False, nonnegative=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{where} = {value!r}: expected a finite number")
    if positive and not value > 0:
        raise SpecError(f"{where} = {value!r}: must be > 0")
    if nonnegative and value < 0:
        raise SpecError(f"{where} = {value!r}: must be >= 0 (use 0 for none)")
    return float(value)


def _count(where, value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SpecError(f"{where} = {value!r}: must be a whole number >= 1")
    return value


def arm_spec_from_dict(data: dict, source: str | None = None) -> ArmSpec:
    """Build and validate an :class:`ArmSpec` from the TOML layout (a dict of sections).

    Raises
    ------
    SpecError
        On an unknown section or key, a missing link field, or a value outside its allowed range.
    """
    where = f"{source}: " if source else ""
    _check_layout(data, where)
    links = [_link(data.get(name), name, where) for name in ("link1", "link2")]
    kwargs = _arm_keys(data.get("arm", {}), where)
    for key in _INERTIA_KEYS:
        if key in data.get("inertia", {}):
            kwargs[key] = _number(f"{where}inertia.{key}", data["inertia"][key], nonnegative=True)
    for key in _DAMPING_KEYS:
        if key in data.get("damping", {}):
            kwargs[key] = _number(f"{where}damping.{key}", data["damping"][key], nonnegative=True)
    limits = {"elements_per_link": (2, 200, "the FEM is dense: 200 elements per link take minutes"),
              "segments_per_link": (2, 60, "MuJoCo's cost per simulated second grows as segments^3.3")}
    for key in _MODEL_KEYS:
        if key in data.get("discretization", {}):
            value = _count(f"{where}discretization.{key}", data["discretization"][key])
            low, high, why = limits[key]
            if not low <= value <= high:
                raise SpecError(f"{where}discretization.{key} = {value!r}: must be {low} … {high} ({why}; 10 is "
                                f"the default)")
            kwargs[key] = value
    if "sensors" in data:
        kwargs["sensors"] = sensors_from_dict(data["sensors"], where)
    if "actuators" in data:
        kwargs["actuators"] = actuators_from_dict(data["actuators"], where)
        for j, joint in enumerate(("shoulder", "elbow")):
            if kwargs["actuators"].backlash_rad[j] > 0 and not kwargs.get(f"{joint}_armature_kg_m2", 0.0) > 0:
                raise SpecError(f"{where}actuators.backlash_rad = {list(kwargs['actuators'].backlash_rad)!r}: the "
                                f"{joint}'s play needs its motor's rotor inertia, inertia.{joint}_armature_kg_m2 > 0 "
                                f"(a massless rotor in the play has no dynamics)")
    return ArmSpec(link1=links[0], link2=links[1], source=source, **kwargs)


def _check_layout(data, where):
    """Only known sections, each a table of known keys (a misspelt one is named with its fix)."""
    for section, body in data.items():
        if section not in _SECTIONS:
            raise SpecError(f"{where}unknown section [{section}]{_suggest(section, _SECTIONS)}; "
                            f"allowed: {', '.join(_SECTIONS)}")
        if not isinstance(body, dict):
            raise SpecError(f"{where}[{section}] must be a table of keys")
        for key in body:
            if key not in _SECTIONS[section]:
                raise SpecError(f"{where}unknown key {section}.{key}{_suggest(key, _SECTIONS[section])}; "
                                f"allowed: {', '.join(_SECTIONS[section])}")


def _link(body, name, where) -> LinkSpec:
    """One link's section: every key present, positive, within a robot arm's range, a thin beam."""
    if body is None:
        raise SpecError(f"{where}missing section [{name}] with keys {', '.join(sorted(_LINK_KEYS))}")
    missing = sorted(_LINK_KEYS - set(body))
    if missing:
        raise SpecError(f"{where}[{name}] is missing {', '.join(missing)}")
    values = {k: _number(f"{where}{name}.{k}", body[k], positive=True) for k in sorted(_LINK_KEYS)}
    for k, v in values.items():
        low, high, unit = _LINK_RANGES[k]
        if not low <= v <= high:
            raise SpecError(f"{where}{name}.{k} = {v!r}: outside {low:g} … {high:g} for a robot arm's link; "
                            f"the value is in {unit} — a unit slip?")
    if values["thickness_m"] > values["length_m"] / 10:
        raise SpecError(f"{where}{name}.thickness_m = {values['thickness_m']!r} m for a {values['length_m']!r} m "
                        f"link: a beam is thin (thickness ≤ length/10); a unit slip?")
    return LinkSpec(**values)


def _arm_keys(arm, where) -> dict:
    """The [arm] section: name, gravity, initial angles (radians, within ±π)."""
    kwargs = {}
    if "name" in arm:
        if not isinstance(arm["name"], str) or not arm["name"]:
            raise SpecError(f"{where}arm.name = {arm['name']!r}: must be a non-empty string")
        kwargs["name"] = arm["name"]
    if "gravity" in arm:
        if not isinstance(arm["gravity"], bool):
            raise SpecError(f"{where}arm.gravity = {arm['gravity']!r}: must be true or false")
        kwargs["gravity"] = arm["gravity"]
    if "initial_angles_rad" in arm:
        angles = arm["initial_angles_rad"]
        if not isinstance(angles, (list, tuple)) or len(angles) != 2:
            raise SpecError(f"{where}arm.initial_angles_rad = {angles!r}: must be [theta1, theta2]")
        angles = tuple(_number(f"{where}arm.initial_angles_rad[{i}]", a) for i, a in enumerate(angles))
        for i, a in enumerate(angles):
            if abs(a) > math.pi:
                raise SpecError(f"{where}arm.initial_angles_rad[{i}] = {a!r}: must lie in [-pi, pi]")
        kwargs["initial_angles_rad"] = angles
    return kwargs


def read_toml(path, what, example):
    """Parse a TOML file, or raise a one-line :class:`SpecError` naming the file, what is wrong with
    it and what a good one is (``what``: "arm spec file", ``example``: "models/two_link.toml")."""
    path = Path(path)
    fix = f"give a TOML {what} such as {example}"
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(f"{what} {str(path)!r} not found; {fix}") from None
    except IsADirectoryError:
        raise SpecError(f"{what} {str(path)!r} is a directory; {fix}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{what} {str(path)!r} is not a text (UTF-8 TOML) file; {fix}") from None
    except OSError as exc:
        raise SpecError(f"{what} {str(path)!r} cannot be read: {exc.strerror}; {fix}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None


def _with_base(path: Path, seen=()) -> dict:
    """The TOML layout of ``path``, on top of the file its top-level ``base`` names (looked up
    beside it, then among the presets in ``models/``): every table of the file replaces the base's
    keys one by one. An overlay without its own ``[arm] name`` is named after its file."""
    data = read_toml(path, "arm spec file", "models/two_link.toml")
    if "base" not in data:
        return data
    base = data.pop("base")
    if not isinstance(base, str) or not base:
        raise SpecError(f"{path}: base = {base!r}: must name an arm spec file, e.g. base = \"two_link_damped.toml\"")
    found = next((c for c in (path.parent / base, MODELS_DIR / base) if c.is_file()), None)
    if found is None:
        raise SpecError(f"{path}: base {base!r} not found beside it nor in {MODELS_DIR}; name an existing arm spec "
                        f"file (relative to this one), e.g. \"two_link_damped.toml\"")
    chain = seen + (path.resolve(),)
    if found.resolve() in chain:
        raise SpecError(f"{path}: base {base!r} leads back to {found}: the chain of bases is a loop; "
                        f"end it at a file without 'base'")
    merged = _with_base(found, chain)
    for table, body in data.items():
        merged[table] = {**merged[table], **body} if isinstance(body, dict) and isinstance(merged.get(table), dict) \
            else body
    if "name" not in data.get("arm", {}):
        merged.setdefault("arm", {})["name"] = path.stem
    return merged


def load_arm_spec(path: str | Path | None = None) -> ArmSpec:
    """Load an arm specification from a TOML file (default: ``models/two_link.toml``).

    A file may start from another, ``base = "two_link_damped.toml"``, and list only what differs
    (the presets ``two_link_damped.toml`` and ``two_link_motors.toml`` do).

    Parameters
    ----------
    path : str or Path, optional
        The TOML file (SI units, angles in radians; see ``models/two_link.toml``).

    Returns
    -------
    ArmSpec

    Raises
    ------
    SpecError
        If the file is missing, is not valid TOML, or holds a bad value (see
        :func:`arm_spec_from_dict`).

    Examples
    --------
    >>> import flexsim as fx
    >>> spec = fx.load_arm_spec()                                   # the paper's Table I
    >>> spec.name, spec.link1.length_m, spec.link2.length_m
    ('two_link', 0.3, 0.3)
    >>> fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH).name             # an overlay of it, with motors
    'two_link_motors'
    """
    path = Path(path) if path is not None else DEFAULT_ARM_SPEC_PATH
    return arm_spec_from_dict(_with_base(path), source=str(path))
