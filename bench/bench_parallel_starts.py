"""Parallel starts of the structured search (`StructuredOptions(workers=...)`): the same search one
start after the other and with every start in its own process, from one run; prints the times, the
ratio, and whether the results are the same to the bit.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_parallel_starts.py [--workers 2] [--starts 4]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

CASES = (("AC15", 0), ("HE4", 0), ("AC4", 4))


def main():
    from flexsim.synthesis import StructuredOptions, hinfstruct
    from flexsim.synthesis.compleib import load_compleib

    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--starts", type=int, default=4)
    args = ap.parse_args()
    print(f"| plant | order | starts | one process (s) | {args.workers} processes (s) | ratio | same result |")
    print("|---|---|---|---|---|---|---|")
    for name, order in CASES:
        p = load_compleib(name)
        out = []
        for w in (1, args.workers):
            t0 = time.perf_counter()
            r = hinfstruct(p.system, order, p.ny, p.nu, lmi_start=False,
                           options=StructuredOptions(starts=args.starts, workers=w))
            out.append((time.perf_counter() - t0, r))
        (t1, a), (t2, b) = out
        same = a.gamma == b.gamma and np.array_equal(a.parameters, b.parameters) and a.starts == b.starts
        print(f"| {name} | {order} | {args.starts} | {t1:.2f} | {t2:.2f} | {t1 / t2:.2f} | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
