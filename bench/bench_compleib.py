"""flexsim.synthesis on the COMPleib benchmark plants of ../shared/compleib/.

    .venv/bin/python bench/bench_compleib.py [--max-states N] [--only NAME,NAME] [--json]

For every plant: hinfsyn_lmi and h2syn_lmi, their γ and ν against the SLICOT references in the
files (γ/γ_opt, ν/ν_opt), time, solver iterations and status; on the regular plants also
python-control's hinfsyn (SLICOT), timed in the same run. Plants the LMI cannot solve get the
reason (size, singular, infeasible, solver) instead of a crash. One table; the worst ratios and
the number solved at the end. BLAS is pinned to one thread (set before numpy loads).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import control  # noqa: E402

from flexsim.errors import SynthesisError  # noqa: E402
from flexsim.synthesis import h2syn_lmi, hinf_norm, hinfsyn_lmi  # noqa: E402
from flexsim.synthesis.compleib import COMPLEIB_DIR, load_compleib  # noqa: E402


def _one(fn, P, ny, nu):
    t0 = time.perf_counter()
    try:
        r = fn(P, ny, nu)
        return {"value": r.gamma if fn is hinfsyn_lmi else r.nu, "bound": r.gamma_bound if fn is hinfsyn_lmi
                else r.nu_bound, "time_s": time.perf_counter() - t0, "iterations": r.iterations, "status": r.status}
    except SynthesisError as exc:
        return {"value": None, "time_s": time.perf_counter() - t0, "status": f"error: {exc}"}


def _slicot(P, ny, nu):
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            K, cl, gam, _ = control.hinfsyn(P, ny, nu)
        return {"gamma_reported": float(gam), "gamma_closed_loop": hinf_norm(cl), "time_s": time.perf_counter() - t0}
    except Exception as exc:  # SLICOT raises a variety of errors on hard plants
        return {"error": f"{type(exc).__name__}: {exc}"[:80], "time_s": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-states", type=int, default=40, help="skip plants with more states (LMI cost grows like n⁴)")
    ap.add_argument("--max-block", type=int, default=64,
                    help="skip plants whose H∞ LMI block n + nw + nz is larger (default 64)")
    ap.add_argument("--only", help="comma-separated plant names")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    names = sorted(p.stem for p in COMPLEIB_DIR.glob("*.json"))
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    rows = []
    t_all = time.perf_counter()
    for name in names:
        plant = load_compleib(name)
        row = {"name": name, "nx": plant.nx, "regular": plant.regular, "hinf_opt": plant.hinf_opt,
               "h2_opt": plant.h2_opt}
        block = plant.nx + plant.nw + plant.nz
        if plant.nx > args.max_states or block > args.max_block:
            row["skipped"] = (f"size: {plant.nx} states > --max-states {args.max_states}" if plant.nx > args.max_states
                              else f"size: LMI block n + nw + nz = {block} > --max-block {args.max_block}")
            rows.append(row)
            continue
        P, ny, nu = plant.system, plant.ny, plant.nu
        row["hinf"] = _one(hinfsyn_lmi, P, ny, nu)
        row["h2"] = _one(h2syn_lmi, P, ny, nu)
        if plant.regular and plant.hinf_opt is not None:   # SLICOT's hinfsyn hangs on e.g. REA4 (not stabilizable)
            row["slicot"] = _slicot(P, ny, nu)
        rows.append(row)
        print(f"  {name}: {time.perf_counter() - t_all:.0f} s", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2, default=float))
        return
    f = lambda x, spec=".4g": "—" if x is None else format(x, spec)  # noqa: E731
    print("| plant | n | regular | γ LMI | γ/γ_opt | time (s) | it | status | ν LMI | ν/ν_opt | time (s) | it | status "
          "| SLICOT hinfsyn γ (closed loop) | SLICOT time (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    ratios_g, ratios_n, solved, tried = [], [], 0, 0
    t_lmi = t_slicot = 0.0
    for r in rows:
        if "skipped" in r:
            print(f"| {r['name']} | {r['nx']} | {'yes' if r['regular'] else 'no'} | {r['skipped']} | | | | | | | | | | | |")
            continue
        cells = []
        for key, ref, acc in (("hinf", r["hinf_opt"], ratios_g), ("h2", r["h2_opt"], ratios_n)):
            x = r[key]
            tried += 1
            ok = x["value"] is not None
            solved += ok
            ratio = x["value"] / ref if ok and ref else None
            if ratio is not None:
                acc.append((ratio, r["name"]))
            status = x["status"] if ok else x["status"][:70].replace("|", "/")
            cells.append(f"{f(x['value'])} | {f(ratio, '.5f')} | {x['time_s']:.2f} | {x.get('iterations', '—')} | {status}")
        s = r.get("slicot")
        sl = "| |"
        if s:
            sl = (f"| {f(s.get('gamma_closed_loop'))} | {s['time_s']:.2f} |" if "error" not in s
                  else f"| {s['error'][:50]} | {s['time_s']:.2f} |")
            if "error" not in s and r["hinf"]["value"] is not None:
                t_lmi += r["hinf"]["time_s"]
                t_slicot += s["time_s"]
        print(f"| {r['name']} | {r['nx']} | {'yes' if r['regular'] else 'no'} | {cells[0]} | {cells[1]} {sl}")
    worst_g = max(ratios_g, default=(None, "—"))
    worst_n = max(ratios_n, default=(None, "—"))
    print(f"\nsolved {solved} of {tried} syntheses on {sum('skipped' not in r for r in rows)} plants "
          f"({sum('skipped' in r for r in rows)} skipped for size); worst γ/γ_opt {f(worst_g[0], '.5f')} "
          f"({worst_g[1]}), worst ν/ν_opt {f(worst_n[0], '.5f')} ({worst_n[1]}) over the plants with a reference; "
          f"H∞ on the regular plants: LMI {t_lmi:.1f} s vs SLICOT hinfsyn {t_slicot:.1f} s; "
          f"total {time.perf_counter() - t_all:.0f} s (OPENBLAS_NUM_THREADS=1)")


if __name__ == "__main__":
    main()
