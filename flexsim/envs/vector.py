"""``FlexibleArmVectorEnv``: N arms in one process, their physics in lock-step (``mujoco.rollout``)."""

from __future__ import annotations

import mujoco
import mujoco.rollout
import numpy as np
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.vector.vector_env import AutoresetMode

from flexsim.sim._lockstep_batch import _CONTROL, _STATE
from flexsim.errors import SpecError
from flexsim.sim.lockstep import size_signature
from flexsim.model.mujoco_arm import diverged
from flexsim.envs.episode import Episode, OBSERVATION, reset_option, reward_terms
from flexsim.envs.flexible_arm import FlexibleArmEnv

__all__ = ["FlexibleArmVectorEnv"]



class _Group:
    """Sub-environments whose models share sizes and steps per sample: one rollout call per step."""

    def __init__(self, rows, episodes, states):
        ep0 = episodes[0]
        m0 = ep0.model
        self.rows = np.asarray(rows)
        self.episodes = episodes
        self.models = [ep.model for ep in episodes]
        self.substeps, self.h = ep0.substeps, ep0.h
        n, nu, nv = len(rows), m0.nu, m0.nv
        self.X = np.ascontiguousarray(states)
        self.st = np.empty((n, self.substeps, self.X.shape[1]))
        self.sd = np.empty((n, self.substeps, m0.nsensordata))
        self.control = np.zeros((n, self.substeps, nu + nv))
        self.nu = nu
        q_off = mujoco.mj_stateSize(m0, mujoco.mjtState.mjSTATE_TIME)
        self.theta_cols = [q_off + ep0.i1, q_off + ep0.i2]
        self.rate_cols = [q_off + m0.nq + ep0.dofs[0], q_off + m0.nq + ep0.dofs[1]]
        self.dof_cols = [nu + ep0.dofs[0], nu + ep0.dofs[1]]
        self.v_adr = ep0.v_adr
        self.limit = np.array([ep.limit for ep in episodes])[:, None]
        self.delayed = np.array([ep.delay_samples == 1 for ep in episodes])
        self.L2 = np.array([ep.L2 for ep in episodes])
        self.datas = None


class FlexibleArmVectorEnv(VectorEnv):
    """``num_envs`` independent flexible arms (:class:`~flexsim.envs.flexible_arm.FlexibleArmEnv`),
    stepped together: one ``mujoco.rollout`` call per step for all the arms whose models share
    their sizes, as the closed-loop engine does for a lock-step batch (the same bits as each arm
    alone). Next-step autoreset (Gymnasium's default): the step after an arm's episode ends
    resets it, ignores its action and returns its first observation with reward 0.

    Parameters
    ----------
    num_envs : int
    nthread : int
        Threads of the rollout (1: the calling thread).
    suite, families, torque_budget_nm, reward_weights, divergence_penalty, fast
        As :class:`~flexsim.envs.flexible_arm.FlexibleArmEnv`.

    Notes
    -----
    ``reset(seed=…, options={"cases": [...]})`` takes one case (or case id) per arm; without it,
    each arm draws its case with the seeded generator. ``infos`` hold, per arm, ``case_id``,
    ``time_s``, ``sample_period_s`` and the reward terms (each with its ``_key`` mask).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs=16, suite="standard", families=None, torque_budget_nm=None, reward_weights=None,
                 divergence_penalty=-100.0, fast=False, nthread=1, render_mode=None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise SpecError(f"num_envs {num_envs!r}: a whole number >= 1")
        if render_mode is not None:
            raise SpecError(f"render_mode {render_mode!r}: the vector environment does not render; render one "
                            f"FlexibleArm-v0")
        self.single = FlexibleArmEnv(suite, families, torque_budget_nm, reward_weights, divergence_penalty, fast)
        self.num_envs = num_envs
        self.single_observation_space = self.single.observation_space
        self.single_action_space = self.single.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self.episodes = [None] * num_envs
        self._ended = np.zeros(num_envs, bool)
        self._groups = []
        self._where = [None] * num_envs                   # arm → (group, row in it)
        self._pool = mujoco.rollout.Rollout(nthread=nthread if nthread > 1 else 0)
        self._nthread = max(1, int(nthread))

    # --- Gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        cases = reset_option(options, "cases")
        if cases is not None and len(cases) != self.num_envs:
            raise SpecError(f"reset options cases: {len(cases)} cases for {self.num_envs} arms; give one per arm")
        states = {}
        for j in range(self.num_envs):
            case = self.single._case(None if cases is None else cases[j]) if cases is not None else \
                self.single.cases[int(self.np_random.integers(len(self.single.cases)))]
            states[j] = self._start(j, case)
        self._ended[:] = False
        self._regroup(states)
        return self._observations(), self._infos()

    def step(self, actions):
        actions = np.asarray(actions, np.float64).reshape(self.num_envs, 2)
        restart = self._ended.copy()
        if restart.any():
            states = {j: self._state(j) for j in range(self.num_envs)}
            for j in np.nonzero(restart)[0]:
                states[j] = self._start(j, self.single.cases[int(self.np_random.integers(len(self.single.cases)))])
            self._regroup(states)
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, bool)
        weights, penalty = self.single.reward_weights, self.single.divergence_penalty
        terms = {name: np.zeros(self.num_envs) for name in weights}
        for g in self._groups:
            self._physics(g, actions[g.rows], restart[g.rows])
            for i, (j, ep) in enumerate(zip(g.rows, g.episodes)):
                if restart[j]:
                    continue
                if ep.failed:
                    terminated[j], rewards[j] = True, penalty
                    continue
                arm_terms = reward_terms(ep, g.X[i][g.theta_cols], ep.torque, weights)
                for name, value in arm_terms.items():
                    terms[name][j] = value
                rewards[j] = arm_terms["tracking"] + arm_terms["vibration"] + arm_terms["effort"]
        truncated = np.array([ep.k >= ep.nsamples and not ep.failed for ep in self.episodes]) & ~restart
        self._ended = terminated | truncated
        infos = self._infos()
        for name, v in terms.items():
            infos[f"reward_{name}"], infos[f"_reward_{name}"] = v, ~restart & ~terminated
        return self._observations(), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs):
        self._pool.close()

    # --- the arms ----------------------------------------------------------------------------

    def _start(self, j, case):
        ep = Episode(case, self.single.suite.arm_spec, self.single.torque_budget_nm, self.single.fast)
        self.episodes[j] = ep
        x = np.empty(mujoco.mj_stateSize(ep.model, _STATE))
        mujoco.mj_getState(ep.model, ep.data, x, _STATE)
        return x

    def _state(self, j):
        g, i = self._where[j]
        return g.X[i].copy()

    def _regroup(self, states):
        keys = {}
        for j, ep in enumerate(self.episodes):
            keys.setdefault((ep.substeps, ep.h, size_signature(ep.model)), []).append(j)
        self._groups = []
        for rows in keys.values():
            g = _Group(rows, [self.episodes[j] for j in rows], np.array([states[j] for j in rows]))
            self._groups.append(g)
            for i, j in enumerate(rows):
                self._where[j] = (g, i)
        for g in self._groups:
            g.datas = [mujoco.MjData(g.models[0]) for _ in range(self._nthread)]

    def _physics(self, g, actions, skip):
        """One sample of every arm of group ``g``: torques clipped and delayed as each case asks,
        held over the substeps in one rollout; arms in ``skip`` (just reset) keep their state."""
        u = np.clip(actions, -g.limit, g.limit)
        applied = u.copy()
        for i, ep in enumerate(g.episodes):
            if g.delayed[i]:
                applied[i], ep.held = ep.held, u[i].copy()
        g.control[:, :, :g.nu] = applied[:, None, :]
        for i, ep in enumerate(g.episodes):
            if ep.disturbance is not None and ep.k < ep.nsamples:
                g.control[i, :, g.dof_cols[0]] = ep.disturbance[ep.k, 0]
                g.control[i, :, g.dof_cols[1]] = ep.disturbance[ep.k, 1]
        self._pool.rollout(g.models, g.datas, g.X, g.control, control_spec=_CONTROL, nstep=g.substeps, state=g.st,
                           sensordata=g.sd, skip_checks=True)
        keep = ~skip
        g.X[keep] = g.st[keep, -1]
        for i, ep in enumerate(g.episodes):
            if skip[i]:
                continue
            ep.k += 1
            ep.torque, ep.v_at_sample = applied[i], float(g.sd[i, 0, g.v_adr])
            ep.v_prev, ep.v_meas = ep.v_meas, float(g.sd[i, -1, g.v_adr])
        bad = diverged(g.X[:, 0], np.array([ep.k for ep in g.episodes]) * g.substeps * g.h,
                       g.sd[:, -1, g.v_adr], g.X[:, g.theta_cols], g.L2) & keep
        for i in np.nonzero(bad)[0]:
            g.episodes[i].failed = True
        for i, ep in enumerate(g.episodes):
            if keep[i] and not ep.failed:
                ep.last_obs = ep.observation(g.X[i][g.theta_cols], g.X[i][g.rate_cols])

    def _observations(self):
        return np.array([ep.last_obs for ep in self.episodes]).reshape(self.num_envs, len(OBSERVATION))

    def _infos(self):
        every = np.ones(self.num_envs, bool)
        return {"case_id": np.array([ep.case.case_id for ep in self.episodes], dtype=object), "_case_id": every,
                "time_s": np.array([ep.k * ep.dt for ep in self.episodes]), "_time_s": every,
                "sample_period_s": np.array([ep.dt for ep in self.episodes]), "_sample_period_s": every}
