"""What the rig controller's strain-rate feedback rests on: rig_robust's gains on the rig and on the
standard suite's arm (the motor preset: no motor lag, no gauge filter), without and with a filter
of the controller's own on each strain (``StrainStructure(strain_filter_hz=...)``), over the 132
grid points of the three loops.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/rig_filter.py [--filters none,200,400]

About 20 s per arm and filter on one core.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    import numpy as np

    from flexsim.io.controller_files import read_controller
    from flexsim.linear.loop_analysis import GridSpec
    from flexsim.design.robust_design import DEFAULT_CONDITIONS, RobustTargets, check_targets
    from flexsim.model.spec import load_arm_spec
    from flexsim.design.strain_structure import StrainStructure

    ap = argparse.ArgumentParser()
    ap.add_argument("--filters", default="none,200,400", help="the controller's own strain filter, Hz (none: no filter)")
    args = ap.parse_args()
    _, record = read_controller(ROOT / "controllers" / "rig_robust.npz")
    x = np.array(record["robust"]["rounds"][-1]["parameters"])
    margin = record["robust"]["design_margin"]
    targets = RobustTargets(nominal_zeta=0.10)
    print("| controller filter | arm | 1 kHz + delay: stable of 132 (least ζ) | 500 Hz | 1 kHz |")
    print("|---|---|---|---|---|")
    for f in args.filters.split(","):
        hz = None if f == "none" else float(f)
        K = StrainStructure(4, targets.dc_stiffness_nm_rad * margin, targets.max_pole_rad_s,
                            strain_filter_hz=hz).controller(x)
        for name in ("two_link_rig", "two_link_motors"):
            check = check_targets(load_arm_spec(ROOT / "models" / f"{name}.toml"), K, DEFAULT_CONDITIONS, GridSpec(),
                                  targets)
            cells = [f"{c['stable']} ({c['min_zeta_flex12']:.3f})" if c["min_zeta_flex12"] is not None
                     else f"{c['stable']}" for c in check["conditions"]]
            print(f"| {'none' if hz is None else f'{hz:g} Hz'} | {name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
