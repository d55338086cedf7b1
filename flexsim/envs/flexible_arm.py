"""``flexsim/FlexibleArm-v0``: the two-link flexible arm on MuJoCo as a Gymnasium environment."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from flexsim.errors import SpecError
from flexsim.evaluation.suite import Case
from flexsim.sim.lockstep import sample_step
from flexsim.model.mujoco_arm import diverged
from flexsim.envs.episode import Episode, OBSERVATION, REWARD_WEIGHTS, reset_option, reward_terms

__all__ = ["FlexibleArmEnv", "motor_budget_nm"]


def motor_budget_nm(suite) -> float:
    """The torque per joint (N·m) a policy may command on ``suite``'s arm: its motors' limit where
    its spec states one (the lower joint's), else the suite's ``torque_budget_nm``.

    Raises
    ------
    SpecError
        Neither states one: give ``torque_budget_nm``.
    """
    from flexsim.model.spec import load_arm_spec

    limits = load_arm_spec(suite.arm_spec).actuators.torque_limit_nm
    if limits is not None:
        return float(min(limits))
    if suite.torque_budget_nm is not None:
        return float(suite.torque_budget_nm)
    raise SpecError(f"suite {suite.name!r}: neither its arm ({suite.arm_spec.name}: no [actuators] current limit) "
                    f"nor its [suite] states a torque_budget_nm; give torque_budget_nm= (N·m per joint) to the "
                    f"environment, or add it to the suite's [suite] table")


class FlexibleArmEnv(gym.Env):
    """The flexible two-link arm of flexsim, on its MuJoCo model, one controller sample per step.

    ## Description

    A planar two-link arm whose links bend (chains of hinged rigid segments with the stiffness of
    the FEM beam, checked against it), driven by torque motors at the shoulder and the elbow. An
    episode is one case of a scenario suite (flexsim's standard suite by default): a rest-to-rest
    move to track, on an arm variant (payload, stiffness, hub inertia, motor armature), with the
    case's sample rate, encoder noise, computation delay, torque budget and disturbance. The
    task is the testbed's: move fast to rest AND damp the links' vibration.

    ## Action Space

    ``Box(-torque_budget_nm, torque_budget_nm, (2,), float64)`` (the motor budget, 0.2 N·m on the
    standard suite; see ``torque_budget_nm``): the shoulder and elbow torques
    (N·m) held over the sample (zero-order hold); clipped at the case's own torque limit where it
    has one, and applied one sample late in the cases with a computation delay.

    ## Observation Space

    ``Box(-inf, inf, (8,), float64)``:

    | index | observation | unit |
    |---|---|---|
    | 0, 1 | θ1, θ2: joint angles as the encoders read them (the case's noise) | rad |
    | 2, 3 | θ̇1, θ̇2: joint rates | rad/s |
    | 4 | v_tip: link 2's tip deflection in its root frame, as its strain sensor reads it | m |
    | 5 | v̇_tip: its backward difference over the sample | m/s |
    | 6, 7 | r1, r2: the reference at this sample | rad |

    ## Rewards

    ``reward = −dt · (w_tracking ‖r − θ‖² + w_vibration v_tip² + w_effort ‖τ‖²)`` after each step,
    the same terms as the run metrics (tracking error, tip vibration, control energy); the
    weights (:data:`~flexsim.envs.episode.REWARD_WEIGHTS`: 1e4 per rad², 1e6 per m², 1 per
    (N·m)² by default) are the ``reward_weights`` argument. Each term is in ``info``
    (``reward_tracking``, ``reward_vibration``, ``reward_effort``). A diverged arm gets
    ``divergence_penalty`` instead (default −100).

    ## Starting State

    At rest at the case's start angles (the links straight, MuJoCo's ``mj_forward``). ``reset``
    draws the case from the suite with the environment's seeded generator, or takes
    ``options={"case": case_id}`` (a case id or a :class:`~flexsim.evaluation.suite.Case`).

    ## Episode End

    Terminated when the simulation diverges (:func:`flexsim.model.mujoco_arm.diverged`: a reset,
    NaN, a runaway tip or joint; the observation is then the last good one); truncated at the
    end of the case's duration.

    ## Arguments

    Parameters
    ----------
    suite : str or path
        ``"standard"`` (flexsim's 60-case suite) or a suite TOML file.
    families : sequence of str, optional
        Only the cases of these families.
    torque_budget_nm : float, optional
        The motor budget per joint (N·m): the action space's bound. By default the arm's own
        (its ``[actuators]``' current limit × torque constant × gear ratio, the lower joint's),
        else the suite's ``torque_budget_nm`` (the standard suite: 0.2 N·m, its limits family's
        budget; useful torques of a move are 0.02–0.2 N·m).
    reward_weights : dict, optional
        ``tracking``, ``vibration``, ``effort`` (any subset).
    divergence_penalty : float
    fast : bool
        The suite's fast path (a larger implicit timestep): about 3× faster, refused by the
        evaluation where it departs from the accurate path.
    render_mode : {None, "rgb_array"}
        MuJoCo's renderer where an OpenGL backend exists (``MUJOCO_GL=egl`` before MuJoCo is
        imported, or ``osmesa``), a 2-D drawing of the arm otherwise.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import flexsim.envs
    >>> env = gym.make("flexsim/FlexibleArm-v0", families=["moves"])
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["case_id"]
    ((8,), 'moves-005')
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, suite="standard", families=None, torque_budget_nm=None, reward_weights=None,
                 divergence_penalty=-100.0, fast=False, render_mode=None):
        from flexsim.evaluation.suite import load_suite

        self.suite = load_suite(None if suite == "standard" else suite)
        if isinstance(families, str):
            raise SpecError(f"families {families!r}: a list of family names, e.g. [{families!r}]")
        self.cases = [c for c in self.suite.cases if families is None or c.family in set(families)]
        if not self.cases:
            known = sorted({c.family for c in self.suite.cases})
            raise SpecError(f"families {list(families)!r}: no case of suite {self.suite.name!r} is in them; its "
                            f"families are {', '.join(known)}")
        if torque_budget_nm is None:
            torque_budget_nm = motor_budget_nm(self.suite)
        if isinstance(torque_budget_nm, bool) or not isinstance(torque_budget_nm, (int, float)) \
                or not (math.isfinite(torque_budget_nm) and torque_budget_nm > 0):
            raise SpecError(f"torque_budget_nm {torque_budget_nm!r}: a finite torque > 0 N·m per joint")
        if render_mode not in (None, "rgb_array"):
            raise SpecError(f"render_mode {render_mode!r}: None or 'rgb_array'")
        bad = set(reward_weights or {}) - set(REWARD_WEIGHTS)
        if bad:
            raise SpecError(f"reward_weights {sorted(bad)!r}: the terms are {', '.join(REWARD_WEIGHTS)}")
        self.reward_weights = {**REWARD_WEIGHTS, **(reward_weights or {})}
        for name, w in self.reward_weights.items():
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w):
                raise SpecError(f"reward_weights[{name!r}] = {w!r}: a finite number")
        if isinstance(divergence_penalty, bool) or not isinstance(divergence_penalty, (int, float)) \
                or not math.isfinite(divergence_penalty):
            raise SpecError(f"divergence_penalty {divergence_penalty!r}: a finite number (the reward of a diverged "
                            f"step, -100 by default)")
        self.divergence_penalty = float(divergence_penalty)
        self.torque_budget_nm = float(torque_budget_nm)
        self.fast = bool(fast)
        self.render_mode = render_mode
        self.action_space = spaces.Box(-self.torque_budget_nm, self.torque_budget_nm, (2,), np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(OBSERVATION),), np.float64)
        self.episode = None
        self._renderer = None

    # --- Gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        case = self._case(reset_option(options, "case"))
        self.episode = Episode(case, self.suite.arm_spec, self.torque_budget_nm, self.fast)
        return self.episode.observation(), self.episode.info()

    def step(self, action):
        ep = self._running()
        try:
            u = np.asarray(action, np.float64).reshape(2)
        except (TypeError, ValueError):
            raise SpecError(f"action {action!r}: two joint torques (N·m), shoulder and elbow, within "
                            f"±{self.torque_budget_nm:g}") from None
        if np.all(np.isfinite(u)):
            u = np.clip(u, -ep.limit, ep.limit)
        else:                                # the engine's rule: a non-finite torque ends the run as a failure
            ep.failed = True
            return ep.last_obs, self.divergence_penalty, True, False, ep.info() | {"diverged": True,
                                                                                   "non_finite_action": True}
        if ep.delay_samples:
            u, ep.held = ep.held, u
        k = ep.k
        obs_before = ep.last_obs
        v_at_sample = sample_step(ep.model, ep.data, u, None if ep.disturbance is None else ep.disturbance[k],
                                  ep.dofs, ep.substeps, ep.v_adr)
        ep.advance(u, v_at_sample)
        d = ep.data
        if diverged(d.time, ep.k * ep.substeps * ep.h, ep.v_meas, (d.qpos[ep.i1], d.qpos[ep.i2]), ep.L2):
            ep.failed = True
            info = ep.info() | {"diverged": True}
            return obs_before, self.divergence_penalty, True, False, info
        theta, rates = ep.joints()
        terms = reward_terms(ep, theta, u, self.reward_weights)
        info = ep.info() | {f"reward_{name}": value for name, value in terms.items()}
        ep.last_obs = obs = ep.observation(theta, rates)
        return obs, terms["tracking"] + terms["vibration"] + terms["effort"], False, ep.k >= ep.nsamples, info

    def render(self):
        if self.render_mode != "rgb_array" or self.episode is None:
            return None
        if self._renderer is None:
            self._renderer = _renderer(self.episode.model)
        if self._renderer is not False:
            try:
                self._renderer.update_scene(self.episode.data, camera=self._camera())
                return self._renderer.render().copy()
            except Exception:                        # a model of another size (a new case): draw
                pass
        from flexsim.envs.drawing import draw_arm

        return draw_arm(self.episode)

    def _camera(self):
        """Looking straight down on the arm's plane, the whole reach in view."""
        ep = self.episode
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = 0.0
        cam.distance = 2.4 * (ep.L1 + ep.L2)
        cam.elevation, cam.azimuth = -90.0, 90.0
        return cam

    def close(self):
        if self._renderer:
            self._renderer.close()
        self._renderer = None

    # --- helpers ---------------------------------------------------------------------------------

    def _case(self, case):
        if case is None:
            return self.cases[int(self.np_random.integers(len(self.cases)))]
        if isinstance(case, str):
            for c in self.cases:
                if c.case_id == case:
                    return c
            where = ("not among this environment's families" if any(c.case_id == case for c in self.suite.cases)
                     else f"not in suite {self.suite.name!r}")
            raise SpecError(f"case {case!r}: {where} (cases such as "
                            f"{', '.join(c.case_id for c in self.cases[:3])}, …)")
        if not isinstance(case, Case):
            raise SpecError(f"case {case!r}: a case id such as {self.cases[0].case_id!r}, or a "
                            f"flexsim.evaluation.suite.Case")
        return case

    def _running(self):
        ep = self.episode
        if ep is None:
            raise SpecError("step() before reset(): call env.reset() first")
        if ep.failed or ep.k >= ep.nsamples:
            raise SpecError(f"step() after the episode ended (case {ep.case.case_id} at t = {ep.k * ep.dt:g} s): "
                            f"call env.reset()")
        return ep


def _renderer(model):
    """MuJoCo's offscreen renderer, or False where no OpenGL backend is there."""
    try:
        r = mujoco.Renderer(model, 480, 480)
    except Exception:
        return False
    return r

