"""hinfstruct (full-order and static structures) against the LMI on COMPleib plants: γ over
SLICOT's verified optimum, time and iterations, from one run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_structured.py [AC4 EB1 ...]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexsim.errors import SynthesisError  # noqa: E402
from flexsim.synthesis import StructuredOptions, hinfstruct, hinfsyn_lmi  # noqa: E402
from flexsim.synthesis.compleib import load_compleib  # noqa: E402

PLANTS = ["AC4", "EB1", "DIS5", "NN13", "EB2", "HE5"]


def main(names):
    print(f"{'plant':<6} {'n':>3}  {'LMI γ/γopt':>11} {'s':>6} {'it':>4}   {'struct γ/γopt':>13} {'s':>6} {'it':>5}"
          f"   {'static γ/γopt':>13}")
    for name in names:
        p = load_compleib(name)
        t = time.perf_counter()
        lmi = hinfsyn_lmi(p.system, p.ny, p.nu)
        t_lmi = time.perf_counter() - t
        t = time.perf_counter()
        st = hinfstruct(p.system, p.system.nstates, p.ny, p.nu, options=StructuredOptions(starts=3))
        t_st = time.perf_counter() - t
        try:
            static = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=2)).gamma / p.hinf_opt
            static = f"{static:>13.4f}"
        except SynthesisError:
            static = f"{'none found':>13}"
        print(f"{name:<6} {p.system.nstates:>3}  {lmi.gamma / p.hinf_opt:>11.5f} {t_lmi:>6.1f} {lmi.iterations:>4}   "
              f"{st.gamma / p.hinf_opt:>13.5f} {t_st:>6.1f} {st.iterations:>5}   {static}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or PLANTS)
