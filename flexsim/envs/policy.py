"""A flexsim controller as a policy of the environment: the baseline a learned policy must beat."""

from __future__ import annotations

import numpy as np

from flexsim.linear.control_laws import as_law, fresh_law

__all__ = ["ControllerPolicy"]


class ControllerPolicy:
    """``policy(obs) -> action``: a controller (a ``.npz`` file, a state space or a
    :class:`~flexsim.linear.control_laws.ControlLaw`) reading the environment's observation.

    Call :meth:`reset` with the episode's sample period (``info["sample_period_s"]``) at every
    ``env.reset``: it zeroes the controller's state and discretizes it at the case's rate. The
    controller reads exactly what the closed-loop engine gives it (the error reference − measured
    angles, v_tip as its sensor reads it), so an episode driven by this policy is ``flexsim run``
    of that case, to the bit (in cases with encoder noise, to rounding: the error is then formed
    from the noisy angle the observation holds, the engine forms it from the noisy reference).

    Parameters
    ----------
    controller : str, path, state space or ControlLaw
        A controller file (``controllers/*.npz``), anything :func:`~flexsim.linear.control_laws.as_law` takes.
    feedback_only : bool
        A two-degree-of-freedom file (``flexsim shape``: its record's ``two_dof``) shapes the
        reference and feeds forward in the engine; the environment's reference is the case's own,
        so such a file is refused unless this says to use its feedback alone.

    Raises
    ------
    SpecError
        A two-degree-of-freedom file without ``feedback_only``.
    """

    def __init__(self, controller, feedback_only=False):
        if isinstance(controller, str) or hasattr(controller, "__fspath__"):
            from flexsim.io.controller_files import read_controller
            from flexsim.errors import SpecError

            path = controller
            controller, record = read_controller(path)
            if record.get("two_dof") and not feedback_only:
                raise SpecError(f"{path}: a two-degree-of-freedom controller (its reference shaped, "
                                f"{record['two_dof'].get('feedforward', 'no')} feedforward); the environment's reference "
                                f"is the case's: pass feedback_only=True to run its feedback alone, or its feedback "
                                f"file ({record.get('feedback_from', 'feedback_from in its record')})")
        self.template = as_law(controller)
        if any(c != "v_tip" for c in self.template.channels):
            from flexsim.errors import SpecError

            raise SpecError(f"controller {self.template.name!r} reads {', '.join(self.template.channels)}: the "
                            f"environment observes the joints and v_tip only; run it with flexsim run or evaluate, "
                            f"whose engine reads the rig's strain gauges")
        self.law = None

    def reset(self, sample_period_s):
        self.law = fresh_law(self.template, sample_period_s)
        self.sample_period_s = sample_period_s
        self._k = 0

    def __call__(self, obs):
        if self.law is None:
            raise RuntimeError("ControllerPolicy.reset(info['sample_period_s']) before the first call")
        theta, ref = obs[0:2], obs[6:8]
        u = self.law.update({"t_s": self._k * self.sample_period_s, "theta_rad": theta, "reference_rad": ref,
                             "error_rad": ref - theta, "v_tip_m": float(obs[4])})
        self._k += 1
        return np.asarray(u, np.float64)
