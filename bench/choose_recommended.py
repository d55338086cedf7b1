"""Choose the recommended controller by the standard suite, and say how it was chosen.

Every candidate runs the standard suite on MuJoCo (`flexsim evaluate`); the one with the most
successes wins (ties: more families at least half successful, then the faster median settling).
Its file is copied to controllers/recommended.npz (and .json) with a ``chosen_by`` block in its
record: the suite, every candidate's counts, the date. Candidates may be two-degree-of-freedom
files (``flexsim shape``): a controller is what a user evaluates, its reference shaping included.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/choose_recommended.py \
        controllers/robust.npz controllers/tuned.npz controllers/pd.npz [--write]

Without --write it only prints the table.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexsim.atomic import atomic_path, write_text_atomic  # noqa: E402
from flexsim.io.controller_files import controller_id  # noqa: E402
from flexsim.evaluation import evaluate, load_suite  # noqa: E402
from flexsim.strict_json import dumps  # noqa: E402


def score(rows):
    fam = defaultdict(lambda: [0, 0])
    for r in rows:
        fam[r["family"]][0] += bool(r["success"])
        fam[r["family"]][1] += 1
    settle = [r["settling_after_move_s"] for r in rows if r["success"] and r.get("settling_after_move_s") is not None]
    return {"success": sum(v[0] for v in fam.values()), "total": sum(v[1] for v in fam.values()),
            "families_half": sum(2 * v[0] >= v[1] for v in fam.values()), "families": len(fam),
            "per_family": {k: f"{v[0]}/{v[1]}" for k, v in sorted(fam.items())},
            "median_settling_s": float(np.median(settle)) if settle else None}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("candidates", nargs="+")
    ap.add_argument("--suite", default=str(ROOT / "models" / "scenarios" / "standard.toml"))
    ap.add_argument("--write", action="store_true", help="copy the winner to controllers/recommended.npz")
    args = ap.parse_args()
    suite = load_suite(args.suite)
    with tempfile.TemporaryDirectory() as out:
        rows = evaluate([Path(c) for c in args.candidates], suite, Path(out))
    by = defaultdict(list)                  # rows name the controller by its file (controller_id)
    for r in rows:
        by[r["controller"]].append(r)
    table = {c: score(by[controller_id(c)]) for c in args.candidates}
    for c, s in table.items():
        print(f"{c:<36} {s['success']:>2}/{s['total']}  families ≥ half: {s['families_half']}/{s['families']}  "
              f"median settling {s['median_settling_s']}  {s['per_family']}")
    best = max(args.candidates, key=lambda c: (table[c]["success"], table[c]["families_half"],
                                               -(table[c]["median_settling_s"] or 1e9)))
    print(f"best by the suite: {best}")
    if args.write:
        data = dict(np.load(best, allow_pickle=False))
        record = json.loads(str(data["record"]))
        record["name"] = "recommended"
        record["chosen_by"] = {"suite": suite.name, "rule": "most successes on the standard suite (flexsim "
                               "evaluate), then families at least half successful, then median settling",
                               "source": Path(best).as_posix(), "candidates": table,
                               "date": datetime.date.today().isoformat()}
        text = dumps(record, indent=2, sort_keys=True)
        data["record"] = np.array(text)
        buf = io.BytesIO()
        np.savez(buf, **data)
        target = ROOT / "controllers" / "recommended.npz"
        with atomic_path(target) as tmp:
            Path(tmp).write_bytes(buf.getvalue())
        write_text_atomic(target.with_suffix(".json"), text + "\n")
        print(f"wrote {target}")


if __name__ == "__main__":
    main()
