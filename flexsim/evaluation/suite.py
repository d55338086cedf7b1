"""Scenario suites: TOML files (``models/scenarios/*.toml``) that expand into closed-loop cases.

A suite is a list of families; each family expands into cases: moves between given
configurations (``kind = "move"``, quintic or step), a sweep of moves across the workspace
(``kind = "workspace"``: every θ2 of a list, every move size of a list), torque pulses at rest
(``kind = "disturbance"``); any family may set its own sample rate, sensor noise, torque limit and
one-sample computation delay, and draw payload, E, stiffness damping, hub inertia and motor
armature uniformly (``draws`` per configuration). A :class:`Case` is fully determined by the suite file and its
seed: the draws of a family use ``numpy.random.default_rng([suite seed, family index])``, so a case
is the same whatever else the suite holds after it and whoever runs it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from flexsim.errors import SpecError
from flexsim.resources import PROJECT_ROOT
from flexsim.model.spec import read_toml

__all__ = ["Case", "Suite", "load_suite", "suite_from_dict", "STANDARD_SUITE_PATH", "FAMILY_KINDS", "family_kind"]

STANDARD_SUITE_PATH = PROJECT_ROOT / "models" / "scenarios" / "standard.toml"

_SUITE_KEYS = {"name", "seed", "arm_spec", "rate_hz", "duration_s", "torque_budget_nm"}
#: The keys every family may set, whatever its kind (each kind adds its own: :data:`FAMILY_KINDS`).
_COMMON_KEYS = frozenset({"name", "kind", "profile", "move_time_s", "duration_s", "draws", "payload_kg", "e_factor",
                          "stiffness_damping_s", "hub_inertia_kg_m2", "armature_factor", "noise_std_rad",
                          "torque_limit_nm", "rate_hz", "delay_samples", "rig_variants"})
_RANGES = ("payload_kg", "e_factor", "stiffness_damping_s", "hub_inertia_kg_m2", "armature_factor")


@dataclass(frozen=True)
class Case:
    """One closed-loop run: what the arm does and how it differs from the suite's arm spec."""

    case_id: str
    family: str
    start_rad: tuple
    target_rad: tuple
    profile: str = "quintic"
    move_time_s: float = 1.0
    duration_s: float = 2.5
    rate_hz: float = 1000.0
    disturbance: tuple | None = None            # (start s, duration s, τ1, τ2)
    payload_kg: float | None = None             # None: the spec's own
    e_factor: float = 1.0
    stiffness_damping_s: float | None = None
    hub_inertia_kg_m2: float | None = None      # None: the spec's own
    armature_factor: float = 1.0                # both motors' armature scaled by this
    noise_std_rad: float = 0.0
    torque_limit_nm: float | None = None
    delay_samples: int = 0
    seed: int = 0
    #: JSON of ``[sensors]`` / ``[actuators]`` keys replacing the suite arm's (a family's
    #: ``rig_variants``), or None: the suite's arm as it is
    rig: str | None = None

    def to_dict(self):
        d = asdict(self)
        if d["rig"] is None:            # a case without rig edits keys its rows as before they existed
            del d["rig"]
        return d


@dataclass(frozen=True)
class Suite:
    name: str
    arm_spec: Path
    cases: list = field(default_factory=list)
    source: str | None = None
    kinds: dict = field(default_factory=dict)      # family name → kind
    warnings: tuple = ()                           # what the file asks that makes little sense
    torque_budget_nm: float | None = None          # the motors' budget a policy gets (Gymnasium), N·m per joint

    def head(self, n):
        """The suite's first ``n`` cases (``--samples``)."""
        return dataclasses.replace(self, cases=self.cases[:n])


def _where(src, fam, key):
    return f"{src + ': ' if src else ''}{'[[family]] ' + repr(fam) + ' ' if fam else '[suite] '}{key}"


def _num(w, v, low=None, high=None, low_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(f"{w} = {v!r}: expected a finite number")
    if low is not None and (v <= low if low_open else v < low):
        raise SpecError(f"{w} = {v!r}: must be {'>' if low_open else '>='} {low:g}")
    if high is not None and v > high:
        raise SpecError(f"{w} = {v!r}: at most {high:g}")
    return float(v)


def _angle_pair(w, v):
    if not (isinstance(v, list) and len(v) == 2):
        raise SpecError(f"{w} = {v!r}: expected [theta1_deg, theta2_deg]")
    out = tuple(math.radians(_num(w, a, -180, 180)) for a in v)
    return out


#: The scenario-family registry: kind → (expander, its own keys). An expander turns a family
#: table into its (start, target) pairs and an optional torque pulse; the keys every family
#: shares (profile, times, noise, budget, rate, delay, draws) are parsed once, by the suite.
FAMILY_KINDS = {}


def family_kind(name, keys=()):
    """Register an expander for ``kind = name``, in the manner of dm_control's ``@SUITE.add``::

        @family_kind("ring", keys=("radius_deg",))
        def _ring(fam, where):
            ...
            return pairs, None          # [(start_rad, target_rad), ...], pulse or None

    ``where(key)`` names a key for an error message (file, family, key)."""
    def add(expander):
        FAMILY_KINDS[name] = (expander, frozenset(keys))
        return expander
    return add


@family_kind("move", keys=("moves_deg",))
def _move_family(fam, where):
    """Moves between given configurations."""
    moves = fam.get("moves_deg")
    if not isinstance(moves, list) or not moves:
        raise SpecError(f"{where('moves_deg')}: a list of [[start θ1, θ2], [target θ1, θ2]]")
    pairs = []
    for i, m in enumerate(moves):
        w = where(f"moves_deg[{i}]")
        if not (isinstance(m, list) and len(m) == 2):
            raise SpecError(f"{w} = {m!r}: expected [[start θ1, θ2], [target θ1, θ2]] in degrees")
        pairs.append((_angle_pair(w, m[0]), _angle_pair(w, m[1])))
    return pairs, None


@family_kind("workspace", keys=("theta1_deg", "theta2_deg", "steps_deg"))
def _workspace_family(fam, where):
    """Every start θ2 of a list, every move size of a list; θ2 moves towards the straight arm."""
    th1 = _num(where("theta1_deg"), fam.get("theta1_deg", 0.0), -180, 180)
    th2s, steps = fam.get("theta2_deg"), fam.get("steps_deg")
    if not isinstance(th2s, list) or not th2s:
        raise SpecError(f"{where('theta2_deg')}: a list of start θ2 (degrees), e.g. [-150, -120, …, 150]")
    if not isinstance(steps, list) or not steps:
        raise SpecError(f"{where('steps_deg')}: a list of move sizes [Δθ1, Δθ2] (degrees)")
    pairs = []
    for i, th2 in enumerate(th2s):
        th2 = _num(where(f"theta2_deg[{i}]"), th2, -170, 170)
        for j, st in enumerate(steps):
            w = where(f"steps_deg[{j}]")
            if not (isinstance(st, list) and len(st) == 2):
                raise SpecError(f"{w} = {st!r}: expected [Δθ1, Δθ2] in degrees")
            d1, d2 = (_num(w, x, -90, 90) for x in st)
            target = (th1 + d1, th2 - d2 if th2 > 0 else th2 + d2)   # every target within the start's range
            pairs.append((_angle_pair(w, [th1, th2]), _angle_pair(w, list(target))))
    return pairs, None


@family_kind("disturbance", keys=("at_deg", "pulse"))
def _disturbance_family(fam, where):
    """A torque pulse at rest at each configuration."""
    at = fam.get("at_deg")
    if not isinstance(at, list) or not at:
        raise SpecError(f"{where('at_deg')}: a list of [θ1, θ2] rest configurations")
    pairs = [(p, p) for p in (_angle_pair(where(f"at_deg[{i}]"), a) for i, a in enumerate(at))]
    pulse = fam.get("pulse")
    w = where("pulse")
    if not (isinstance(pulse, list) and len(pulse) == 4):
        raise SpecError(f"{w} = {pulse!r}: expected [start s, duration s, τ1 N·m, τ2 N·m]")
    return pairs, (_num(w, pulse[0], 0), _num(w, pulse[1], 0, low_open=True), _num(w, pulse[2], -10, 10),
                   _num(w, pulse[3], -10, 10))


def _suite_head(head, source, root):
    """[suite]: (name, seed, rate, duration, arm spec path, torque budget or None)."""
    if not isinstance(head, dict):
        raise SpecError(f"{source + ': ' if source else ''}suite = {head!r}: [suite] is a table (name, seed, "
                        f"arm_spec, rate_hz, duration_s, torque_budget_nm)")
    for key in head:
        if key not in _SUITE_KEYS:
            raise SpecError(f"{_where(source, None, key)}: unknown key; allowed: {', '.join(sorted(_SUITE_KEYS))}")
    seed = head.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise SpecError(f"{_where(source, None, 'seed')} = {seed!r}: a whole number 0 … 2^32-1")
    rate = _num(_where(source, None, "rate_hz"), head.get("rate_hz", 1000.0), 0, 1e5, low_open=True)
    duration = _num(_where(source, None, "duration_s"), head.get("duration_s", 2.5), 0, 600, low_open=True)
    arm = head.get("arm_spec", "models/two_link_motors.toml")
    if not isinstance(arm, str):
        raise SpecError(f"{_where(source, None, 'arm_spec')} = {arm!r}: a path to an arm spec TOML")
    # a relative spec path is the suite file's neighbour when it is there, else the project's
    near = Path(source).parent / arm if source else None
    arm_path = Path(arm) if Path(arm).is_absolute() else (near if near is not None and near.is_file() else Path(root) / arm)
    if not arm_path.is_file():
        raise SpecError(f"{_where(source, None, 'arm_spec')} = {arm!r}: no such file (looked for {str(arm_path)!r}"
                        f"{' and ' + repr(str(near)) if near is not None and near != arm_path else ''})")
    budget = head.get("torque_budget_nm")
    if budget is not None:
        budget = _num(_where(source, None, "torque_budget_nm"), budget, 0, 1e3, low_open=True)
    return head.get("name", "suite"), seed, rate, duration, arm_path, budget


def _common(fam, where, rate, duration):
    """The keys every family shares, checked once."""
    profile = fam.get("profile", "quintic")
    if profile not in ("quintic", "step", "septic", "optimal"):
        raise SpecError(f"{where('profile')} = {profile!r}: 'quintic', 'septic', 'step' or 'optimal' (the fastest "
                        f"septic move within torque_limit_nm, planned per controller)")
    if profile == "optimal" and fam.get("torque_limit_nm") is None:
        raise SpecError(f"{where('profile')} = 'optimal': a planned move needs the family's torque_limit_nm (the "
                        f"budget it is planned within)")
    limit = fam.get("torque_limit_nm")
    delay = fam.get("delay_samples", 0)
    if delay not in (0, 1) or isinstance(delay, bool):
        raise SpecError(f"{where('delay_samples')} = {delay!r}: 0, or 1 for a one-sample computation delay")
    draws = fam.get("draws", 1)
    if isinstance(draws, bool) or not isinstance(draws, int) or not 1 <= draws <= 10000:
        raise SpecError(f"{where('draws')} = {draws!r}: a whole number 1 … 10000")
    return dict(profile=profile,
                move_time_s=_num(where("move_time_s"), fam.get("move_time_s", 1.0), 0, 600, low_open=True),
                duration_s=_num(where("duration_s"), fam.get("duration_s", duration), 0, 600, low_open=True),
                noise_std_rad=_num(where("noise_std_rad"), fam.get("noise_std_rad", 0.0), 0, 0.1),
                torque_limit_nm=None if limit is None else _num(where("torque_limit_nm"), limit, 0, 1e3, low_open=True),
                rate_hz=_num(where("rate_hz"), fam.get("rate_hz", rate), 0, 1e5, low_open=True),
                delay_samples=delay), draws


def _ranges(fam, where):
    """The uniform draws a family asks for: key → (low, high)."""
    ranges = {}
    for key in _RANGES:
        if key in fam:
            r, w = fam[key], where(key)
            if not (isinstance(r, list) and len(r) == 2):
                raise SpecError(f"{w} = {r!r}: expected [low, high] for a uniform draw")
            lo, hi = (_num(w, x, 0) for x in r)
            positive = key in ("e_factor", "armature_factor")
            if hi < lo or (positive and lo <= 0):
                raise SpecError(f"{w} = {r!r}: need 0 {'<' if positive else '<='} low <= high")
            ranges[key] = (lo, hi)
    return ranges


def _rig_variants(fam, where):
    """A family's ``rig_variants``: tables of ``sensors`` / ``actuators`` keys, each replacing the
    suite arm's (checked as a spec section is); [None] without."""
    import json

    from flexsim.model.rig import actuators_from_dict, sensors_from_dict

    variants = fam.get("rig_variants")
    if variants is None:
        return [None]
    w = where("rig_variants")
    if not isinstance(variants, list) or not variants:
        raise SpecError(f"{w} = {variants!r}: a list of tables such as {{actuators = {{coulomb_nm = [2e-3, 1e-3]}}}}")
    out = []
    for i, v in enumerate(variants):
        if not isinstance(v, dict) or not v or set(v) - {"sensors", "actuators"}:
            raise SpecError(f"{w}[{i}] = {v!r}: a table of 'sensors' and/or 'actuators' keys")
        for section, check in (("sensors", sensors_from_dict), ("actuators", actuators_from_dict)):
            if section in v:
                if not isinstance(v[section], dict):
                    raise SpecError(f"{w}[{i}].{section} = {v[section]!r}: a table of its keys")
                check(v[section], f"{w}[{i}].")
        out.append(json.dumps(v, sort_keys=True))
    return out


def _family(fi, fam, source, seed, rate, duration):
    """One family's cases and warnings."""
    fname = fam.get("name", f"family{fi + 1}")

    def where(key):
        return _where(source, fname, key)
    allowed = _COMMON_KEYS.union(*(keys for _, keys in FAMILY_KINDS.values()))
    for key in fam:
        if key not in allowed:
            raise SpecError(f"{where(key)}: unknown key; allowed: {', '.join(sorted(allowed))}")
    kind = fam.get("kind", "move")
    if kind not in FAMILY_KINDS:
        raise SpecError(f"{where('kind')} = {kind!r}: one of {', '.join(map(repr, FAMILY_KINDS))}")
    common, draws = _common(fam, where, rate, duration)
    pairs, disturbance = FAMILY_KINDS[kind][0](fam, where)
    warnings = []
    if disturbance is None and common["profile"] != "step" and common["move_time_s"] >= common["duration_s"]:
        warnings.append(f"family {fname!r}: the move ({common['move_time_s']:g} s) is not over before the run ends "
                        f"({common['duration_s']:g} s): its cases cannot settle")
    if disturbance is not None and disturbance[0] >= common["duration_s"]:
        warnings.append(f"family {fname!r}: the pulse starts at {disturbance[0]:g} s, after the run ends "
                        f"({common['duration_s']:g} s): it never acts")
    ranges = _ranges(fam, where)
    variants = _rig_variants(fam, where)
    rng = np.random.default_rng([seed, fi])
    cases = []
    for (start, target), rig in ((p, v) for p in pairs for v in variants):
        for _ in range(draws):
            drawn = {key: float(rng.uniform(*ranges[key])) for key in _RANGES if key in ranges}
            case_seed = int(rng.integers(0, 2**31 - 1))
            cases.append(Case(
                case_id=f"{fname}-{len(cases):03d}", family=fname, start_rad=start, target_rad=target,
                disturbance=disturbance, payload_kg=drawn.get("payload_kg"), e_factor=drawn.get("e_factor", 1.0),
                stiffness_damping_s=drawn.get("stiffness_damping_s"),
                hub_inertia_kg_m2=drawn.get("hub_inertia_kg_m2"), armature_factor=drawn.get("armature_factor", 1.0),
                seed=case_seed, rig=rig, **common))
    return fname, kind, cases, warnings


def suite_from_dict(data, source=None, root=PROJECT_ROOT) -> Suite:
    """Validate and expand a suite (the TOML layout as a dict)."""
    for key in data:
        if key not in ("suite", "family"):
            raise SpecError(f"{source + ': ' if source else ''}unknown section [{key}]; allowed: [suite], [[family]]")
    where = source + ": " if source else ""
    name, seed, rate, duration, arm_path, budget = _suite_head(data.get("suite", {}), source, root)
    families = data.get("family", [])
    if not isinstance(families, list) or not families:
        raise SpecError(f"{where}no [[family]] tables: a suite needs at least one")
    if not all(isinstance(f, dict) for f in families):
        raise SpecError(f"{where}family = {families!r}: each [[family]] is a table (name, kind, moves_deg, …)")
    cases, kinds, warnings = [], {}, []
    for fi, fam in enumerate(families):
        fname, kind, fcases, fwarn = _family(fi, fam, source, seed, rate, duration)
        kinds[fname] = kind
        cases += fcases
        warnings += fwarn
    ids = [c.case_id for c in cases]
    if len(set(ids)) != len(ids):
        raise SpecError(f"{where}two families share a name: case ids must be unique")
    return Suite(name=str(name), arm_spec=arm_path, cases=cases, source=source, kinds=kinds,
                 warnings=tuple(warnings), torque_budget_nm=budget)


def load_suite(path=None) -> Suite:
    """Read and expand a suite file (default ``models/scenarios/standard.toml``).

    Parameters
    ----------
    path : str or Path, optional
        The suite TOML (angles in degrees, ``_deg`` keys).

    Returns
    -------
    Suite
        Its cases, in order (seeded draws expanded).

    Examples
    --------
    >>> from flexsim.evaluation import load_suite
    >>> suite = load_suite()
    >>> len(suite.cases)
    60
    """
    path = Path(path) if path is not None else STANDARD_SUITE_PATH
    return suite_from_dict(read_toml(path, "suite file", "models/scenarios/standard.toml"),
                           source=str(path))
