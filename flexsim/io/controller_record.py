"""The record every controller file carries, whatever method made it: one type for all of them.

A controller file (:mod:`flexsim.io.controller_files`) stores its record as JSON: the fields below,
which every method fills the same way, and the method's own (``details``: an LMI design's γ and
ν, a tuned design's gains and grid, a robust design's rounds), stored beside them at the top
level. ``runs_on`` states the arm spec the controller runs on, so ``flexsim run`` and
``flexsim evaluate`` read it from the file instead of guessing it from the method. Light: no
python-control, no synthesis stack.

Examples
--------
>>> rec = ControllerRecord.from_dict({"name": "pd", "method": "pd", "arm_spec": "models/two_link_motors.toml",
...                                   "runs_on": "models/two_link_motors.toml", "gains": {"kp": 1.0}})
>>> rec.details
{'gains': {'kp': 1.0}}
>>> rec.run_spec_path().name
'two_link_motors.toml'
"""

from __future__ import annotations

import dataclasses
import datetime
from dataclasses import dataclass, field
from pathlib import Path

from flexsim.errors import ControllerFileError
from flexsim.resources import PROJECT_ROOT

__all__ = ["ControllerRecord", "run_spec_path", "versions"]


@dataclass(frozen=True)
class ControllerRecord:
    """What a controller file says about its controller.

    Attributes
    ----------
    name : str
        The controller's name (a file's stem by default).
    method : str
        The registered method that made it (:mod:`flexsim.methods`), or what a hand-made file says.
    arm_spec : str or None
        The arm spec it was made for (portable: relative to the project, or name and hash).
    runs_on : str or None
        The arm spec it runs on by default. The LMI designs are made on the undamped paper arm
        with design damping and run on the damped preset; every other method runs on its own.
        None in files written before the field existed: the method's registration decides.
    rate_hz : float or None
        The sample rate its sampled loop is verified at (Hz).
    controller_order, inputs, outputs : int, tuple, tuple
        States and signal names of the controller.
    verification : dict
        The loop on the spec's own full-order FEM, continuous and sampled
        (:func:`flexsim.design.arm_synthesis.verification_record`).
    theta_rad : tuple
        The configuration it was designed at (rad).
    time_s : float or None
        Wall time of its synthesis (s).
    versions : dict
        Package versions it was made with.
    created : str or None
        ISO 8601 date and time (UTC).
    details : dict
        The method's own fields.
    """

    name: str
    method: str
    arm_spec: str | None = None
    runs_on: str | None = None
    rate_hz: float | None = None
    controller_order: int | None = None
    inputs: tuple = ()
    outputs: tuple = ()
    verification: dict = field(default_factory=dict)
    theta_rad: tuple = ()
    time_s: float | None = None
    versions: dict = field(default_factory=dict)
    created: str | None = None
    details: dict = field(default_factory=dict)

    def __post_init__(self):
        for key in ("name", "method"):
            value = getattr(self, key)
            if not isinstance(value, str) or not value:
                raise ControllerFileError(f"controller record: {key} = {value!r}: a non-empty string")
        clash = set(self.details) & _COMMON
        if clash:
            raise ControllerFileError(f"controller record {self.name!r}: details {sorted(clash)} are common fields; pass them "
                            f"as such")

    @classmethod
    def from_dict(cls, data: dict) -> "ControllerRecord":
        """The record of a stored JSON dict: common fields by name, everything else the method's own."""
        if not isinstance(data, dict):
            raise ControllerFileError(f"controller record: {type(data).__name__}, not a JSON object")
        common = {k: data[k] for k in _COMMON if k in data}
        for key in ("inputs", "outputs", "theta_rad"):
            if key in common:
                common[key] = tuple(common[key])
        if "name" not in common or "method" not in common:
            raise ControllerFileError(f"controller record: no {'name' if 'name' not in common else 'method'}; a flexsim "
                            f"controller record names its controller and the method that made it")
        return cls(**common, details={k: v for k, v in data.items() if k not in _COMMON})

    def to_dict(self) -> dict:
        """The stored form: the common fields and the method's own, one flat JSON object."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "details"}
        for key in ("inputs", "outputs", "theta_rad"):
            out[key] = list(out[key])
        return {**out, **self.details}

    def run_spec_path(self) -> Path:
        """The arm spec file this controller runs on (:func:`run_spec_path`)."""
        return run_spec_path(self.runs_on, self.method, self.arm_spec)


#: The ``method`` of a controller given as an object (no file, no record of its own).
OBJECT_METHODS = ("user", "law")


def run_spec_path(runs_on, method, arm_spec) -> Path:
    """The arm spec file a controller runs on: ``runs_on`` when its record states it (and it
    exists), else the rule of its method's registration (older files): the spec it was made for
    (``arm_spec``) for a method registered to run on its own arm; the damped preset otherwise, and
    for a method no one registered. A controller object without a record (``package.module:object``,
    method ``user`` or ``law``) runs on the motor preset, the arm of the standard suite, so ``run``
    and ``evaluate`` run it on one arm."""
    from flexsim.methods import METHODS
    from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH

    if runs_on:
        p = PROJECT_ROOT / runs_on
        if p.is_file():
            return p
    if method in OBJECT_METHODS:
        return MOTORS_ARM_SPEC_PATH
    registered = METHODS.get(method)
    if registered is not None and registered.runs_on == "own" and arm_spec:
        p = PROJECT_ROOT / arm_spec
        if p.is_file():
            return p
    return DAMPED_ARM_SPEC_PATH


_COMMON = frozenset(f.name for f in dataclasses.fields(ControllerRecord)) - {"details"}


def versions() -> dict:
    """The versions of the packages a controller is made with."""
    import clarabel
    import control
    import cvxpy
    import mujoco
    import numpy as np
    import scipy

    from flexsim._version import __version__

    return {"flexsim": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "control": control.__version__, "cvxpy": cvxpy.__version__,
            "clarabel": getattr(clarabel, "__version__", "?"), "mujoco": mujoco.__version__}


def now_utc() -> str:
    """The creation stamp of a record."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
