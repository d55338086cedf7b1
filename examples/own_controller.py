"""Bring your own controller: a python-control StateSpace of your own design, run on the nonlinear
MuJoCo arm and evaluated on a scenario suite beside a committed one — no .npz needed.

    .venv/bin/python examples/own_controller.py [--samples N]

The controller reads the tracking errors e = r − θ (rad) and outputs the joint torques (N·m): here
a collocated PD with a derivative filter, written in python-control. Any module on the Python path
can hold one: `flexsim run --controller examples.own_controller:K_PD` and
`flexsim evaluate --controllers examples.own_controller:K_PD,controllers/pd.npz` take it by name.
"""

import argparse
import sys
from pathlib import Path

import control

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: τ = kp e + kd s/(s/p + 1) e per joint: kp 1 N·m/rad, kd 0.05 / 0.01 N·m·s/rad, pole 2000 rad/s.
K_PD = control.ss(control.append(*(control.tf([kd + 1.0 / 2000.0, 1.0], [1.0 / 2000.0, 1.0])
                                    for kd in (0.05, 0.01))), name="K_PD")
K_PD = control.ss(K_PD.A, K_PD.B, K_PD.C, K_PD.D, inputs=["e1", "e2"], outputs=["tau1", "tau2"], name="K_PD")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=6, help="cases of the standard suite (default 6)")
    ap.add_argument("--out", default="runs/own_controller")
    args = ap.parse_args()
    from flexsim.evaluation import evaluate, load_suite
    from flexsim.evaluation.report import report_markdown

    suite = load_suite().head(args.samples)
    rows = evaluate(["examples.own_controller:K_PD", "controllers/pd.npz"], suite, args.out)
    print(report_markdown(rows, suite))


if __name__ == "__main__":
    main()
