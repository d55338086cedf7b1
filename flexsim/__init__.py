"""flexsim: a testbed for robust control of flexible-link robot arms.

The front door: ``import flexsim as fx`` gives one function per main job, each loaded on first
use (``import flexsim`` itself loads the spec types and the errors only)::

    spec = fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH)          # an arm (TOML)
    fem = fx.arm_fem(spec)                                     # its FEM, linearized at rest
    arm = fx.MujocoArm.from_spec(spec)                         # its MJCF chain on MuJoCo (fx.build_mjcf: the XML)
    design = fx.synthesize(spec, "pd")                         # a controller by any registered method
    fx.save_controller("runs/pd.npz", design)                  # … and read back: fx.load_controller
    move = fx.Reference(start_rad, target_rad, "quintic", 1.0) # a move (fx.plan_move: the fastest in a budget)
    result = fx.run_closed_loop(spec, arm, design.controller, move, fx.RunOptions(2.5))
    fx.record_run(result, "runs/pd.rrd")                       # for the rerun viewer
    fx.evaluate(["controllers/recommended.npz"], fx.load_suite(), "runs/evaluate")

Data flows one way (docs/architecture.md)::

    ArmSpec ─┬─► FEM linear model ─► design plant ─► synthesis ─► controller
             └─► MJCF ─► MuJoCo nonlinear arm ◄── closed-loop run ◄──┘ ─► metrics, .rrd, figures
"""

from flexsim.errors import ControllerFileError, FlexsimError, SimulationDiverged, SpecError, SynthesisError
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, DEFAULT_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH, ArmSpec, LinkSpec, load_arm_spec

from flexsim._version import __version__

#: The front door's names and the module each lives in, imported on first use: the FEM pulls in
#: python-control and scipy.signal, MuJoCo and the synthesis stack (cvxpy) are heavier still, and
#: `flexsim --help` and `import flexsim` must start fast (bench/bench_startup.py).
_LAZY = {
    # the model
    "FemModel": "model.fem", "arm_fem": "model.fem", "link_fem": "model.fem",
    "build_mjcf": "model.mjcf", "MujocoArm": "model.mujoco_arm",
    # design
    "synthesize": "methods",
    "save_controller": "io.controller_files", "load_controller": "io.controller_files",
    "analyze_loop": "linear.loop_analysis", "robustness_grid": "linear.loop_analysis",
    # motion and simulation
    "Reference": "sim.mujoco_loop", "RunOptions": "sim.mujoco_loop", "run_closed_loop": "sim.mujoco_loop",
    "plan_move": "motion.planning", "FrictionCompensation": "sim.friction_compensation",
    # evaluation and recordings
    "evaluate": "evaluation", "load_suite": "evaluation",
    "record_run": "io.record", "read_signals": "io.record",
    "read_log": "io.logs", "write_log": "io.logs", "log_from_run": "io.logs",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value                    # once: the next lookup is a plain attribute
        return value
    raise AttributeError(f"module 'flexsim' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "ArmSpec", "LinkSpec", "load_arm_spec", "DEFAULT_ARM_SPEC_PATH", "DAMPED_ARM_SPEC_PATH", "MOTORS_ARM_SPEC_PATH",
    *_LAZY,
    "FlexsimError", "SpecError", "ControllerFileError", "SynthesisError", "SimulationDiverged",
]
