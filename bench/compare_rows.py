"""Compare the rows of two `flexsim evaluate` runs case by case: did a change keep behaviour?

Joins the two `results.parquet` tables on (controller file, case id) and prints, per controller,
how many cases were compared, how many outcome flags differ (stable, settled, success, ...), and
the largest difference of every numeric metric (absolute and relative). Fields renamed between
versions are matched with `--rename OLD=NEW`; families whose definition changed on purpose are
left out with `--skip-family`.

    .venv/bin/python bench/compare_rows.py runs/before runs/after \
        --rename settling_time_s=settling_after_move_s --skip-family limits

Exits 1 when any compared flag differs or a metric differs by more than `--rtol` (default 1e-9).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pyarrow.parquet as pq

FLAGS = ("stable", "diverged", "settled", "within_limits", "success")
METRICS = ("settling_after_move_s", "final_error_rad", "linear_final_error_rad", "residual_tip_m", "tip_peak_m",
           "peak_torque_nm", "energy_n2m2s", "time_at_limit_s")


def _table(folder, rename):
    """{(controller file stem, case id): row} of one evaluation's results.parquet."""
    out = {}
    for row in pq.read_table(Path(folder) / "results.parquet").to_pylist():
        row = {rename.get(k, k): v for k, v in row.items()}
        out[(Path(str(row.get("controller_file") or row["controller"])).stem, row["case_id"])] = row
    return out


def _differs(a, b, rtol):
    """Values differ: one missing and not the other, or beyond ``rtol`` relative."""
    if a is None or b is None or a != a or b != b:
        return (a is None or a != a) != (b is None or b != b)
    return abs(a - b) > rtol * max(abs(a), abs(b), 1e-300)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--rename", action="append", default=[], metavar="OLD=NEW")
    p.add_argument("--skip-family", action="append", default=[], metavar="NAME")
    p.add_argument("--rtol", type=float, default=1e-9)
    args = p.parse_args(argv)
    rename = dict(r.split("=", 1) for r in args.rename)
    a, b = _table(args.before, rename), _table(args.after, rename)
    common = [k for k in a if k in b and a[k]["family"] not in args.skip_family]
    bad = 0
    print(f"{len(common)} cases in both ({len(a)} before, {len(b)} after; skipped families: "
          f"{', '.join(args.skip_family) or 'none'})")
    print("| controller | cases | flags differing | largest relative metric difference (field, case) |\n|---|---|---|---|")
    for file in sorted({k[0] for k in common}):
        keys = [k for k in common if k[0] == file]
        flags = [(f, k[1]) for k in keys for f in FLAGS if f in a[k] and f in b[k] and bool(a[k][f]) != bool(b[k][f])]
        worst, field = 0.0, "-"
        for f in METRICS:
            for k in keys:
                if f not in a[k] or f not in b[k]:              # a field one version does not have
                    continue
                x, y = a[k][f], b[k][f]
                if _differs(x, y, args.rtol):
                    rel = math.inf if x is None or y is None else abs(x - y) / max(abs(x), abs(y), 1e-300)
                    if rel > worst:
                        worst, field = rel, f"{f}, {k[1]}"
        bad += len(flags) + (worst > args.rtol)
        shown = ", ".join(f"{f} {c}" for f, c in flags[:3]) if flags else "0"
        print(f"| {file} | {len(keys)} | {shown} | {worst:.3g} ({field}) |")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
