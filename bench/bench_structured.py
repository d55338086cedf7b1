"""hinfstruct on COMPleib from one run: every regular plant up to 40 states with a verified optimum
at full order (γ over SLICOT's optimum, time beside the LMI's), and static output feedback (order 0)
on those plants and on the ones with published static values.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_structured.py [--starts N] [--cap S] [NAME ...]
    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_structured.py --published-only --static-starts 6 \
        --start-scale plant --workers 2

``--start-scale plant`` spreads the static searches' random starts at the plant's own gain size
(``StructuredOptions.start_scale``); ``--workers`` runs their starts in processes.

Full order takes the LMI start (``lmi_start="auto"``) and ``--starts`` starts in all (default 1:
the LMI start alone; more adds cold random starts); static output feedback ``--static-starts``
random starts (default 3) scaled as the structure's own. Every search is capped at ``--cap``
seconds (default 120). The published static values (γ/published) are MATLAB's hinfstruct and
HIFOO's, as quoted in the literature: AC15 15.2, HE4 22.84, HF2D11 7.72e4, DLR2 4.01e3.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexsim.errors import SynthesisError  # noqa: E402
from flexsim.synthesis import StructuredOptions, hinfstruct, hinfsyn_lmi  # noqa: E402
from flexsim.synthesis.compleib import COMPLEIB_DIR, load_compleib  # noqa: E402

#: Static output feedback H∞ values published for MATLAB's hinfstruct and HIFOO.
PUBLISHED_STATIC = {"AC15": 15.2, "HE4": 22.84, "HF2D11": 7.72e4, "DLR2": 4.01e3}


def regular_plants(max_states=40):
    out = []
    for f in sorted(COMPLEIB_DIR.glob("*.json")):
        d = json.loads(f.read_text())
        if d.get("regular") and d.get("hinf_opt") and d["nx"] <= max_states:
            out.append((d["nx"], d["name"]))
    return [name for _, name in sorted(out)]               # the small plants first


def _search(p, order, starts, cap, start_scale=None, workers=1):
    t = time.perf_counter()
    try:
        r = hinfstruct(p.system, order, p.ny, p.nu, options=StructuredOptions(
            starts=starts, time_limit_s=cap, start_scale=start_scale, workers=workers))
        return r.gamma, time.perf_counter() - t, sum(s.get("outcome") == "ok" for s in r.starts), ""
    except SynthesisError as exc:
        best = exc.best["objective"] if exc.best else None
        return best, time.perf_counter() - t, 0, f"SynthesisError (best kept: {best})"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--static-starts", type=int, default=3)
    ap.add_argument("--cap", type=float, default=120.0)
    ap.add_argument("--start-scale", default=None, help="static searches: 'plant' or a number (default: unit)")
    ap.add_argument("--workers", type=int, default=1, help="static searches: starts in this many processes")
    ap.add_argument("--published-only", action="store_true", help="only the table against the published static values")
    args = ap.parse_args(argv)
    scale = None if args.start_scale is None else ("plant" if args.start_scale == "plant" else float(args.start_scale))
    names = [] if args.published_only else (args.names or regular_plants())
    print(f"{'plant':<7} {'n':>3}  {'LMI γ/γopt':>10} {'s':>6}   {'full γ/γopt':>11} {'s':>6} {'×LMI':>6} {'ok':>3}"
          f"   {'static γ':>11} {'s':>6} {'ok':>3}")
    ratios, times, within, below = [], [], 0, 0
    for name in names:
        p = load_compleib(name)
        t = time.perf_counter()
        lmi = hinfsyn_lmi(p.system, p.ny, p.nu)
        t_lmi = time.perf_counter() - t
        g, t_full, ok, why = _search(p, p.system.nstates, args.starts, args.cap)
        rel = g / p.hinf_opt if g else float("nan")
        within += bool(g and rel <= 1.01)
        below += bool(g and rel < 1 - 1e-6)
        ratios.append(t_full / t_lmi)
        times.append(t_full)
        gs, t_s, ok_s, why_s = _search(p, 0, args.static_starts, args.cap, scale, args.workers)
        print(f"{name:<7} {p.system.nstates:>3}  {lmi.gamma / p.hinf_opt:>10.5f} {t_lmi:>6.1f}   {rel:>11.5f} "
              f"{t_full:>6.1f} {t_full / t_lmi:>6.1f} {ok:>3}   {gs if gs else float('nan'):>11.5g} {t_s:>6.1f} "
              f"{ok_s:>3}  {why or why_s}", flush=True)
    if names:
        print(f"full order: {within}/{len(names)} within 1 % of the optimum, {below} below it; median time "
              f"{statistics.median(ratios):.2g}× the LMI's; the longest {max(times):.3g} s")
    if not args.names:
        print(f"\nstatic output feedback against the published values (MATLAB hinfstruct, HIFOO), "
              f"{args.static_starts} starts, start scale {args.start_scale or 'unit'}:")
        for name, pub in PUBLISHED_STATIC.items():
            p = load_compleib(name)
            gs, t_s, ok_s, why = _search(p, 0, args.static_starts, args.cap, scale, args.workers)
            print(f"{name:<7} {p.system.nstates:>3}  γ {gs if gs else float('nan'):.5g}  published {pub:g}  "
                  f"γ/published {gs / pub if gs else float('nan'):.4f}  {t_s:.1f} s  {why}", flush=True)


if __name__ == "__main__":
    main()
