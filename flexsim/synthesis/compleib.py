"""COMPleib benchmark plants (Leibfritz 2004) as generalized plants for :mod:`flexsim.synthesis`.

The plants live outside the package, one JSON file per plant (A, B1, B2, C1, C2, D11, D12, D21,
D22; ``regular``; SLICOT reference optima ``hinf_opt`` / ``h2_opt``), by default in
``../shared/compleib`` beside the project, or where ``FLEXSIM_COMPLEIB`` points.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

from flexsim.errors import SpecError

__all__ = ["CompleibPlant", "load_compleib", "COMPLEIB_DIR"]

COMPLEIB_DIR = Path(os.environ.get("FLEXSIM_COMPLEIB",
                                   Path(__file__).resolve().parents[3] / "shared" / "compleib"))


@dataclass(frozen=True)
class CompleibPlant:
    name: str
    system: control.StateSpace      # inputs [w; u], outputs [z; y]
    nx: int
    nw: int
    nu: int
    nz: int
    ny: int
    regular: bool
    hinf_opt: float | None
    h2_opt: float | None
    assumptions: dict


def _mat(d, key, rows, cols):
    v = d.get(key)
    # Absent, empty or described in words ("zero (ny x nu)"): a zero block.
    M = np.zeros((rows, cols)) if v is None or isinstance(v, str) or (isinstance(v, list) and not v) \
        else np.array(v, float)
    return M.reshape(rows, cols)


def load_compleib(name, directory=None) -> CompleibPlant:
    """One plant by name (e.g. ``"HE1"``).

    Raises
    ------
    SpecError
        If the file is missing or malformed.
    """
    path = Path(directory or COMPLEIB_DIR) / f"{name}.json"
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(f"COMPleib plant {name!r}: {path} not found; set FLEXSIM_COMPLEIB to the folder "
                        f"of the plant files") from None
    except (OSError, ValueError) as exc:
        raise SpecError(f"COMPleib plant {name!r}: {path} cannot be read ({exc})") from None
    nx, nw, nu, nz, ny = (int(d[k]) for k in ("nx", "nw", "nu", "nz", "ny"))
    A = _mat(d, "A", nx, nx)
    B = np.hstack([_mat(d, "B1", nx, nw), _mat(d, "B2", nx, nu)])
    C = np.vstack([_mat(d, "C1", nz, nx), _mat(d, "C2", ny, nx)])
    D = np.block([[_mat(d, "D11", nz, nw), _mat(d, "D12", nz, nu)],
                  [_mat(d, "D21", ny, nw), _mat(d, "D22", ny, nu)]])
    sys = control.ss(A, B, C, D, inputs=[f"w{i + 1}" for i in range(nw)] + [f"u{i + 1}" for i in range(nu)],
                     outputs=[f"z{i + 1}" for i in range(nz)] + [f"y{i + 1}" for i in range(ny)], name=name)
    return CompleibPlant(name, sys, nx, nw, nu, nz, ny, bool(d.get("regular")), d.get("hinf_opt"), d.get("h2_opt"),
                         {"assumptions": d.get("assumptions"), "failures": d.get("assumption_failures")})
