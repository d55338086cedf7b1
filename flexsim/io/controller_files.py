"""Controller files: ``controllers/*.npz`` (state-space matrices, signal names, the record as
JSON) with a ``.json`` record beside them, and how a record names its inputs portably.

Light on purpose (numpy and python-control only): reading a controller to run it never loads
the synthesis stack (cvxpy).
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

from dataclasses import dataclass

import numpy as np

from flexsim.atomic import atomic_path, write_text_atomic
from flexsim.errors import ControllerFileError
from flexsim.resources import CONTROLLERS_DIR, PROJECT_ROOT
from flexsim.tustin import inverse_tustin

__all__ = ["save_controller", "load_controller", "read_controller", "portable_source", "run_arm_spec_path",
           "CONTROLLERS_DIR", "COLLOCATED_METHODS", "is_reference", "controller_id", "check_rate"]

COLLOCATED_METHODS = ("pd", "tuned")
_ROOT = PROJECT_ROOT


def run_arm_spec_path(record):
    """The arm spec a controller is run on by default: the one its record states (``runs_on``);
    for a file written before records stated it, its method's registration (:mod:`flexsim.methods`):
    the spec its record names, or, for the LMI designs and controllers of no registered method,
    the damped paper preset (:func:`flexsim.io.controller_record.run_spec_path`)."""
    from flexsim.io.controller_record import run_spec_path

    return run_spec_path(record.get("runs_on"), record.get("method"), record.get("arm_spec"))


def portable_source(path):
    """A spec file named portably: relative to the project when inside it, else by name and hash."""
    if path is None:
        return None
    p = Path(path).resolve()
    try:
        return p.relative_to(_ROOT).as_posix()
    except ValueError:
        import hashlib

        try:
            digest = hashlib.sha256(p.read_bytes()).hexdigest()[:16]
        except OSError:
            return p.name
        return f"{p.name} (sha256 {digest})"


def save_controller(path, controller):
    """Write ``path`` (.npz: A, B, C, D, signal names, the record as JSON) and ``path``.json,
    both atomically.

    Parameters
    ----------
    path : str or Path
        The file to write; it must end in ``.npz`` (its record goes beside it as ``.json``).
    controller : ArmController
        An :class:`~flexsim.design.arm_synthesis.ArmController` (or anything with ``controller``, a
        state space, and ``record``, a dict).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> import flexsim as fx
    >>> design = fx.synthesize(fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH), "pd")
    >>> path = fx.save_controller(pathlib.Path(tempfile.mkdtemp()) / "pd.npz", design)
    >>> K, record = fx.load_controller(path)
    >>> np.array_equal(K.D, design.controller.D), record["method"], path.with_suffix(".json").exists()
    (True, 'pd', True)
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ControllerFileError(f"controller file {str(path)!r}: controller files end in .npz")
    K = controller.controller
    from flexsim.strict_json import dumps

    text = dumps(controller.record, indent=2, sort_keys=True)
    buf = io.BytesIO()
    np.savez(buf, A=np.asarray(K.A), B=np.asarray(K.B), C=np.asarray(K.C), D=np.asarray(K.D),
             inputs=np.array(K.input_labels), outputs=np.array(K.output_labels), record=np.array(text))
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(buf.getvalue())
    write_text_atomic(path.with_suffix(".json"), text + "\n")
    return path


@dataclass(frozen=True)
class ControllerMatrices:
    """A controller as stored: x' = A x + B y, u = C x + D y with signal names — what a run
    needs, without importing python-control (about 1.6 s of start-up: it loads scipy.signal,
    scipy.stats and matplotlib). :meth:`to_statespace` gives the ``control.StateSpace``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple
    outputs: tuple
    name: str = "controller"

    @property
    def ninputs(self):
        return self.B.shape[1]

    @property
    def noutputs(self):
        return self.C.shape[0]

    @property
    def nstates(self):
        return self.A.shape[0]

    def to_statespace(self):
        import control

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(self.inputs), outputs=list(self.outputs),
                          name=self.name)


_REFERENCE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def is_reference(text) -> bool:
    """``package.module:object`` (a controller object to import), not a file path."""
    return bool(_REFERENCE.match(str(text))) and not Path(str(text)).exists()


def controller_id(source) -> str:
    """What names a controller in rows, reports and file names: a file's stem, an object's name."""
    return str(source).rsplit(":", 1)[1].split(".")[-1] if is_reference(source) else Path(source).stem


def read_controller(path):
    """Read a controller file without python-control: (:class:`ControllerMatrices`, record dict).

    ``path`` may also be a reference ``package.module:object`` to a python-control ``StateSpace``
    (or a :class:`ControllerMatrices`): continuous, it is used as the files are (Tustin at the
    run's rate); discrete, it is stored as its exact inverse-Tustin equivalent and runs only at
    its own rate (the record's ``rate_hz``, checked by :func:`check_rate`). A reference to a
    :class:`~flexsim.linear.control_laws.ControlLaw`, or to a plain function ``f(t_s, measured)``, gives
    that law (no linear form: runs and evaluations only).

    Raises
    ------
    ControllerFileError
        If the file is missing or is not a flexsim controller.
    """
    import zipfile

    if is_reference(path):
        return _from_object(str(path))
    path = Path(path)
    if path.is_dir():
        raise ControllerFileError(f"controller {str(path)!r} is a directory; pass a file such as controllers/recommended.npz")
    if not path.is_file():
        raise ControllerFileError(f"controller file {str(path)!r} not found; make one with flexsim synth")
    if not zipfile.is_zipfile(path):
        raise ControllerFileError(f"{path}: not a flexsim controller file (not an .npz archive; truncated or another kind "
                        f"of file); make one with flexsim synth")
    try:
        with np.load(path, allow_pickle=False) as z:
            mats = {k: np.atleast_2d(np.asarray(z[k], dtype=float)) for k in "ABCD"}
            inputs, outputs = [str(s) for s in z["inputs"]], [str(s) for s in z["outputs"]]
            record = json.loads(str(z["record"]))
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise ControllerFileError(f"{path}: not a flexsim controller file ({type(exc).__name__}: {exc}); make one with "
                        f"flexsim synth") from None
    bad = [k for k, M in mats.items() if not np.all(np.isfinite(M))]
    if bad:
        raise ControllerFileError(f"{path}: controller matrices {', '.join(bad)} hold NaN or infinite entries; synthesize it "
                        f"again (flexsim synth)")
    A, B, C, D = (mats[k] for k in "ABCD")
    if A.size == 0:                                  # a static gain: no states
        A = np.zeros((0, 0))
        B = np.zeros((0, D.shape[1])) if B.size == 0 else B
        C = np.zeros((D.shape[0], 0)) if C.size == 0 else C
    n = A.shape[0]
    shapes_fit = (A.shape == (n, n) and B.shape[0] == n and C.shape[1] == n and D.shape == (C.shape[0], B.shape[1])
                  and len(inputs) == B.shape[1] and len(outputs) == C.shape[0])
    if not shapes_fit:
        raise ControllerFileError(f"{path}: controller matrices do not fit together (A {A.shape}, B {B.shape}, C {C.shape}, "
                        f"D {D.shape}, {len(inputs)} input and {len(outputs)} output names)")
    return ControllerMatrices(A, B, C, D, tuple(inputs), tuple(outputs), path.stem), record


def _from_object(ref):
    """A controller object named ``module:object``, as (ControllerMatrices, record)."""
    import importlib
    import os
    import sys

    module, _, attr = ref.partition(":")
    if os.getcwd() not in sys.path:          # the working directory too, as `python -m` has it
        sys.path.append(os.getcwd())
    try:
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ControllerFileError(f"controller {ref!r}: cannot import it ({type(exc).__name__}: {exc}); give "
                        f"package.module:object on the Python path, or a .npz file") from None
    if isinstance(obj, ControllerMatrices):
        return obj, {"name": controller_id(ref), "method": "user", "source": ref}
    from flexsim.linear.control_laws import ControlLaw, LinearLaw, as_law

    if isinstance(obj, LinearLaw) and obj.method == "tustin":
        obj = obj.controller                    # as the files run: with its linear twin and analyses
    mats = [getattr(obj, k, None) for k in ("A", "B", "C", "D")]
    if any(m is None for m in mats):
        if not (isinstance(obj, ControlLaw) or callable(obj)):
            raise ControllerFileError(f"controller {ref!r}: a {type(obj).__name__}, not a controller: give a python-control "
                            f"StateSpace with inputs (e1, e2[, v_tip]) and outputs (tau1, tau2), a flexsim ControlLaw, "
                            f"or a function f(t_s, measured) -> (tau1, tau2)")
        law = as_law(obj, name=controller_id(ref))      # a law: run as it is, no linear form
        return law, {**law.record, "name": controller_id(ref), "source": ref}
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in mats)
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0))
    record = {"name": controller_id(ref), "method": "user", "source": ref}
    dt = getattr(obj, "dt", 0)
    if dt not in (0, None, False):
        if dt is True or not dt > 0:
            raise ControllerFileError(f"controller {ref!r}: a discrete state space needs its sample time (dt = {dt!r})")
        A, B, C, D = inverse_tustin(A, B, C, D, float(dt))
        record["rate_hz"] = 1.0 / float(dt)
        record["discrete"] = True
    if not all(np.isfinite(M).all() for M in (A, B, C, D)):
        raise ControllerFileError(f"controller {ref!r}: its matrices hold NaN or infinite entries")
    names = (tuple(getattr(obj, "input_labels", [f"u{i}" for i in range(B.shape[1])])),
             tuple(getattr(obj, "output_labels", [f"y{i}" for i in range(C.shape[0])])))
    return ControllerMatrices(A, B, C, D, *names, name=controller_id(ref)), record


def check_rate(record, rate_hz):
    """A discrete controller runs at its own rate only."""
    if record.get("discrete") and abs(record["rate_hz"] - rate_hz) > 1e-9 * rate_hz:
        raise ControllerFileError(f"controller {record.get('source', record.get('name'))!r} is discrete at "
                        f"{record['rate_hz']:g} Hz; the run samples at {rate_hz:g} Hz: give a continuous controller, "
                        f"or run at its rate")


def load_controller(path):
    """Read a controller file: (control.StateSpace, record dict).

    Parameters
    ----------
    path : str or Path
        A controller file (``.npz``), or ``package.module:object`` naming a python-control
        StateSpace.

    Returns
    -------
    K : control.StateSpace
        u = K y, its inputs and outputs named (e1, e2, then what it reads; tau1, tau2).
    record : dict
        How it was made and verified (``method``, ``runs_on``, ``verification``, …).

    Raises
    ------
    ControllerFileError
        If the file is missing or is not a flexsim controller.

    Examples
    --------
    >>> import flexsim as fx
    >>> from flexsim.resources import CONTROLLERS_DIR
    >>> K, record = fx.load_controller(CONTROLLERS_DIR / "rig_recommended.npz")
    >>> K.input_labels, K.output_labels, record["runs_on"]
    (['e1', 'e2', 'strain_root1', 'strain_root2'], ['tau1', 'tau2'], 'models/two_link_rig.toml')
    """
    K, record = read_controller(path)
    if not hasattr(K, "to_statespace"):
        raise ControllerFileError(f"controller {str(path)!r} is a {record.get('law', 'control law')} without a linear form; "
                        f"this command analyses linear controllers (a .npz file or a python-control StateSpace); "
                        f"flexsim run and flexsim evaluate take any law")
    try:
        return K.to_statespace(), record
    except ValueError as exc:
        raise ControllerFileError(f"{path}: controller matrices do not fit together ({exc})") from None
