"""Start-up cost of the command line: wall time of `flexsim --help`, `flexsim run --help` and of
the imports a `flexsim run` makes (cvxpy must not be among them).

    .venv/bin/python bench/bench_startup.py

Best of 5 runs each (machines are noisy); OPENBLAS_NUM_THREADS=1.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

EXE = Path(sys.executable).with_name("flexsim")
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")


def best(cmd, n=5):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, check=True)
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    for args in (["--help"], ["run", "--help"]):
        print(f"flexsim {' '.join(args):<12} {best([str(EXE), *args]):.3f} s (target <= 0.15 s for --help)")
    probe = ("import sys, flexsim.cli, flexsim.io.controller_files, flexsim.sim.mujoco_loop; "
             "print(' '.join(m for m in ('cvxpy', 'clarabel', 'matplotlib') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=ENV).stdout.strip()
    print(f"modules a run imports among cvxpy, clarabel, matplotlib: {loaded or 'none'}")


if __name__ == "__main__":
    main()
