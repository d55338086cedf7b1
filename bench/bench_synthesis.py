"""Benchmark: LMI synthesis time and iterations against design order, LMI against Riccati
(SLICOT through python-control), and the whole paper workflow (not a test; run by hand).

    .venv/bin/python bench/bench_synthesis.py [--orders 12,20,30,40] [--skip-workflow]

The Riccati solvers need the rigid double poles off the imaginary axis, so the LMI-vs-Riccati
rows use the design plant with rigid_shift_rad_s = 0.3 (where SLICOT's closed loop is stable);
the workflow row uses models/design.toml as committed.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy loads: 2 cores oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")


import argparse
import time
import warnings

import control

from flexsim.design.arm_synthesis import paper_workflow
from flexsim.design.weighted import weighted_plants, load_design_spec
from flexsim.model.fem import arm_fem
from flexsim.model.spec import load_arm_spec
from flexsim.synthesis import hinf_norm, hinfsyn_lmi


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--orders", default="12,20,30,40")
    parser.add_argument("--skip-workflow", action="store_true")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    spec = load_arm_spec()
    base = load_design_spec()
    fem = arm_fem(spec)
    print(f"{'order':>5} {'LMI γ':>9} {'Riccati γ':>10} {'LMI/Ric':>8} {'LMI s':>7} {'iters':>6} {'Riccati s':>10} "
          f"{'time ratio':>10}")
    for order in (int(x) for x in args.orders.split(",")):
        design = type(base)(**{**base.to_dict(), "flexible_modes": (order - 12) // 2, "rigid_shift_rad_s": 0.3})
        plants = weighted_plants(fem, design)
        P = plants.reduced[list(range(6)) + [11, 12], :]
        t0 = time.perf_counter()
        K, _, _, _ = control.hinfsyn(P, 2, 2)
        t_ric = time.perf_counter() - t0
        g_ric = hinf_norm(P.lft(K, 2, 2))
        r = hinfsyn_lmi(P, 2, 2)
        print(f"{P.nstates:>5} {r.gamma:>9.5f} {g_ric:>10.5f} {r.gamma / g_ric:>8.4f} {r.time_s:>7.2f} {r.iterations:>6} "
              f"{t_ric:>10.3f} {r.time_s / t_ric:>10.0f}", flush=True)
    if not args.skip_workflow:
        res = paper_workflow(spec, base)
        ok = sum(not isinstance(d, Exception) for _, d in res["mixed"])
        iters = res["h2"].record["solver"]["iterations"] + res["hinf"].record["solver"]["iterations"] + sum(
            d.record["solver"]["iterations"] for _, d in res["mixed"] if not isinstance(d, Exception))
        print(f"paper workflow (H2, H∞, {len(res['mixed'])} mixed of which {ok} feasible) at order "
              f"{res['plants'].reduced.nstates}: {res['time_s']:.1f} s, {iters} solver iterations in all")


if __name__ == "__main__":
    main()
