"""Controllers as python objects, for tests/test_own_controllers.py."""

import control

from flexsim.io.controller_files import CONTROLLERS_DIR, load_controller

_pd, _ = load_controller(CONTROLLERS_DIR / "pd.npz")
#: controllers/pd.npz as a continuous python-control StateSpace
PD = control.ss(_pd.A, _pd.B, _pd.C, _pd.D, inputs=["e1", "e2"], outputs=["tau1", "tau2"], name="PD")
#: the same, Tustin-discretized at 1 kHz: discrete, it runs at 1 kHz only
PD_1KHZ = PD.sample(1e-3, method="tustin")
PD_500HZ = PD.sample(2e-3, method="tustin")
NOT_A_CONTROLLER = 42


class PDStep:
    """controllers/pd.npz's law as a callable object: discretized by scipy (bilinear, its own
    implementation) and stepped with numpy matrix products — an independent path to the same law."""

    def reset(self, sample_period_s):
        import numpy as np
        import scipy.signal

        self.Ad, self.Bd, self.Cd, self.Dd, _ = scipy.signal.cont2discrete(
            (np.asarray(_pd.A), np.asarray(_pd.B), np.asarray(_pd.C), np.asarray(_pd.D)), sample_period_s, "bilinear")
        self.x = np.zeros(self.Ad.shape[0])

    def __call__(self, t_s, measured):
        y = measured["error_rad"]
        u = self.Cd @ self.x + self.Dd @ y
        self.x = self.Ad @ self.x + self.Bd @ y
        return u


#: a callable object (copied per run, reset before each)
PD_CALLABLE = PDStep()


def p_law(t_s, measured):
    """A stateless proportional law on the encoder angles: a plain function."""
    return 0.5 * (measured["reference_rad"] - measured["theta_rad"])


from flexsim.linear.control_laws import BatchedControlLaw  # noqa: E402


class FilteredP(BatchedControlLaw):
    """τ = kp · x with x a first-order filter of the error, for many arms in one numpy call."""

    reads_v_tip = False
    calls = 0

    def reset_batch(self, sample_period_s, n_arms):
        import numpy as np

        self.x = np.zeros((n_arms, 2))
        self.a = sample_period_s / (sample_period_s + 0.002)
        FilteredP.calls = 0

    def update_batch(self, measured):
        FilteredP.calls += 1
        self.x = self.x + self.a * (measured["error_rad"] - self.x)
        return 0.8 * self.x


FILTERED_P = FilteredP()


def raising(t_s, measured):
    """A law whose code fails at its 4th sample."""
    if t_s > 0.0025:
        raise ValueError("gain table not loaded")
    return (0.0, 0.0)


def strings(t_s, measured):
    """A law that returns what no torque is."""
    return ("a", "b")
