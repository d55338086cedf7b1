"""Controllers as python objects, for tests/test_own_controllers.py."""

import control

from flexsim.controller_files import CONTROLLERS_DIR, load_controller

_pd, _ = load_controller(CONTROLLERS_DIR / "pd.npz")
#: controllers/pd.npz as a continuous python-control StateSpace
PD = control.ss(_pd.A, _pd.B, _pd.C, _pd.D, inputs=["e1", "e2"], outputs=["tau1", "tau2"], name="PD")
#: the same, Tustin-discretized at 1 kHz: discrete, it runs at 1 kHz only
PD_1KHZ = PD.sample(1e-3, method="tustin")
PD_500HZ = PD.sample(2e-3, method="tustin")
NOT_A_CONTROLLER = 42
