"""The Gymnasium environment: Gymnasium's own checker, seeded determinism, and one engine behind
two interfaces — the recommended controller as a policy reproduces the engine's run of the same case
to the bit; the vector environment reproduces each arm alone."""

import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flexsim.envs  # noqa: F401
from flexsim.envs.policy import ControllerPolicy
from flexsim.errors import SpecError
from flexsim.evaluation.cases import case_run
from flexsim.sim.mujoco_loop import run_closed_loops

ROOT = Path(__file__).resolve().parent.parent
RECOMMENDED = str(ROOT / "controllers" / "robust.npz")      # the recommended feedback before the spread design: a pure feedback file
TWO_DOF = str(ROOT / "controllers" / "recommended.npz")


@pytest.fixture(scope="module")
def env():
    # a budget that never binds: the engine runs a case without a torque limit unclipped (the steps
    # take 1.6 N·m), so the policy's episode is the engine's run to the bit only without the clip
    e = gym.make("flexsim/FlexibleArm-v0", torque_budget_nm=5.0)
    yield e
    e.close()


def _episode(env, case, policy=None, steps=None):
    obs, info = env.reset(options={"case": case})
    if policy is not None:
        policy.reset(info["sample_period_s"])
    out = {"obs": [obs], "torque": [], "v_tip": [], "reward": []}
    n = 0
    while steps is None or n < steps:
        obs, r, term, trunc, info = env.step(policy(obs) if policy is not None else np.zeros(2))
        out["obs"].append(obs)
        out["torque"].append(info["torque_nm"])
        out["v_tip"].append(info["v_tip_m"])
        out["reward"].append(r)
        n += 1
        if term or trunc:
            out["end"] = (term, trunc)
            break
    return {k: np.array(v) if k != "end" else v for k, v in out.items()}


def test_gymnasium_checker_passes():
    e = gym.make("flexsim/FlexibleArm-v0", families=["moves"]).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                   # its advice on unbounded / unnormalized Boxes
        check_env(e, skip_render_check=True)


def test_the_action_space_is_the_motor_budget_and_random_actions_keep_the_arm(tmp_path):
    """The action space is the motors' budget: the standard suite's 0.2 N·m (its [suite]), the rig's
    current limit × torque constant × gear (1.5 A · 7.1e-3 N·m/A · 50), and a suite stating neither
    is refused by name. Random actions within it run a whole episode without the arm running away
    (at the old ±5 N·m, ``action_space.sample()`` diverged within 30–400 samples)."""
    e = gym.make("flexsim/FlexibleArm-v0", families=["moves"]).unwrapped
    assert e.action_space.high.tolist() == [0.2, 0.2] and e.action_space.low.tolist() == [-0.2, -0.2]
    rig = gym.make("flexsim/FlexibleArm-v0", suite=str(ROOT / "models" / "scenarios" / "rig.toml")).unwrapped
    np.testing.assert_allclose(rig.action_space.high, [1.5 * 7.1e-3 * 50] * 2, rtol=1e-12)
    e.reset(seed=1)
    e.action_space.seed(1)
    n, term, trunc = 0, False, False
    while not (term or trunc):
        _, _, term, trunc, info = e.step(e.action_space.sample())
        n += 1
    assert trunc and not term and n == e.episode.nsamples
    assert np.abs(info["torque_nm"]).max() <= 0.2
    text = (ROOT / "models" / "scenarios" / "standard.toml").read_text().replace("torque_budget_nm = 0.2\n", "")
    (tmp_path / "s.toml").write_text(text.replace('arm_spec = "models/', f'arm_spec = "{ROOT}/models/'))
    with pytest.raises(SpecError, match="torque_budget_nm"):
        gym.make("flexsim/FlexibleArm-v0", suite=str(tmp_path / "s.toml"))
    assert gym.make("flexsim/FlexibleArm-v0", suite=str(tmp_path / "s.toml"),
                    torque_budget_nm=0.3).unwrapped.action_space.high.tolist() == [0.3, 0.3]


def test_a_seeded_reset_gives_the_same_episode_bit_for_bit(env):
    a = env.reset(seed=7)
    b = env.reset(seed=7)
    assert a[1]["case_id"] == b[1]["case_id"]
    np.testing.assert_array_equal(a[0], b[0])
    cases = {env.reset(seed=s)[1]["case_id"] for s in range(12)}
    assert len(cases) > 3                                  # the seed draws the case
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.05, 0.05, (300, 2))
    runs = []
    for _ in range(2):
        env.reset(seed=11)
        runs.append(np.array([env.step(a)[0] for a in actions]))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("case", ["moves-005", "delay-000", "rate-500-000", "disturbance-000", "steps-000"])
def test_the_recommended_controller_as_a_policy_is_the_engines_run_to_the_bit(env, case):
    ep = _episode(env, case, ControllerPolicy(RECOMMENDED))
    c = env.unwrapped.episode.case
    run = run_closed_loops([case_run(RECOMMENDED, c, env.unwrapped.suite.arm_spec)], linear_twin=False)[0]
    n = len(run.theta)
    assert ep["end"] == (False, True) and len(ep["torque"]) == n         # truncated at the case's end
    np.testing.assert_array_equal(ep["obs"][:n, 0:2], run.theta)          # noise-free: the true angles
    np.testing.assert_array_equal(ep["torque"], run.torque)
    np.testing.assert_array_equal(ep["v_tip"], run.v_tip)
    np.testing.assert_array_equal(ep["obs"][:n, 6:8], run.reference)


def test_a_two_degree_of_freedom_file_is_refused_unless_its_feedback_is_asked_for(env):
    with pytest.raises(SpecError, match="two-degree-of-freedom.*feedback_only=True"):
        ControllerPolicy(TWO_DOF)
    ep = _episode(env, "moves-005", ControllerPolicy(TWO_DOF, feedback_only=True), steps=50)
    assert len(ep["torque"]) == 50 and np.all(np.isfinite(ep["torque"]))


def test_reward_terms_are_the_metrics_terms(env):
    ep = _episode(env, "moves-005", ControllerPolicy(RECOMMENDED), steps=400)
    obs, torque = ep["obs"], ep["torque"]
    e = obs[1:, 6:8] - obs[1:, 0:2]                          # noise-free: the measured angles are the true ones
    expected = -1e-3 * (1e4 * (e**2).sum(1) + 1e6 * obs[1:, 4] ** 2 + (torque**2).sum(1))
    np.testing.assert_allclose(ep["reward"], expected, rtol=1e-12, atol=1e-18)


def test_a_random_policy_ends_by_truncation_or_divergence_and_diverged_is_terminated():
    e = gym.make("flexsim/FlexibleArm-v0", families=["moves"], torque_budget_nm=50.0).unwrapped
    obs, _ = e.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(3000):
        obs2, r, term, trunc, info = e.step(rng.choice([-50.0, 50.0], 2))
        assert np.all(np.isfinite(obs2)) and np.isfinite(r)
        if term:
            assert info["diverged"] and r == -100.0
            np.testing.assert_array_equal(obs2, obs)        # the last good observation
            break
        obs = obs2
        if trunc:
            break
    assert term or trunc
    with pytest.raises(SpecError, match="after the episode ended"):
        e.step(np.zeros(2))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_action_ends_the_episode_as_the_vector_env_does(bad):
    """The single environment: a NaN or inf torque is the divergence penalty and the end (MuJoCo
    would zero it with a warning and go on), the observation the last good one, no further step."""
    e = gym.make("flexsim/FlexibleArm-v0", families=["moves"]).unwrapped
    obs, _ = e.reset(seed=0)
    obs1, *_ = e.step(np.zeros(2))
    obs2, r, term, trunc, info = e.step(np.array([0.0, bad]))
    assert term and not trunc and r == -100.0 and info["diverged"] and info["non_finite_action"]
    np.testing.assert_array_equal(obs2, obs1)
    with pytest.raises(SpecError, match="after the episode ended"):
        e.step(np.zeros(2))


def test_bad_arguments_name_the_field():
    with pytest.raises(SpecError, match="families"):
        gym.make("flexsim/FlexibleArm-v0", families=["nope"])
    with pytest.raises(SpecError, match="reward_weights"):
        gym.make("flexsim/FlexibleArm-v0", reward_weights={"speed": 1.0})
    e = gym.make("flexsim/FlexibleArm-v0").unwrapped
    with pytest.raises(SpecError, match="reset"):
        e.step(np.zeros(2))
    with pytest.raises(SpecError, match="case 'x'"):
        e.reset(options={"case": "x"})
    with pytest.raises(SpecError, match="case 3: a case id"):
        e.reset(options={"case": 3})
    with pytest.raises(SpecError, match=r"families 'moves': a list of family names, e.g. \['moves'\]"):
        gym.make("flexsim/FlexibleArm-v0", families="moves")
    for weights in ({"tracking": math.nan}, {"effort": math.inf}):
        with pytest.raises(SpecError, match="reward_weights"):
            gym.make("flexsim/FlexibleArm-v0", reward_weights=weights)
    with pytest.raises(SpecError, match="divergence_penalty"):
        gym.make("flexsim/FlexibleArm-v0", divergence_penalty=math.nan)
    moves = gym.make("flexsim/FlexibleArm-v0", families=["moves"]).unwrapped
    with pytest.raises(SpecError, match="'noise-000': not among this environment's families"):
        moves.reset(options={"case": "noise-000"})
    moves.reset(options={"case": "moves-000"})
    with pytest.raises(SpecError, match="reads strain_root1, strain_root2: the environment observes"):
        ControllerPolicy(str(ROOT / "controllers" / "rig_robust.npz"))
    with pytest.raises(SpecError, match=r"action .*: two joint torques"):
        moves.step(np.zeros(3))


def test_vector_env_arms_are_each_arm_alone_to_the_bit(env):
    cases = ["moves-005", "rate-500-000", "delay-000"]            # two physics groups (1 kHz, 500 Hz)
    vec = gym.make_vec("flexsim/FlexibleArm-v0", num_envs=3, vectorization_mode="vector_entry_point")
    obs, infos = vec.reset(options={"cases": cases})
    assert list(infos["case_id"]) == cases
    rng = np.random.default_rng(5)
    actions = rng.uniform(-0.02, 0.02, (1300, 3, 2))
    traj, ends, rewards, times = [obs], [], [], []
    for a in actions:
        obs, r, term, trunc, infos = vec.step(a)
        traj.append(obs)
        ends.append(term | trunc)
        rewards.append(r)
        times.append(infos["time_s"])
    traj, ends, rewards, times = np.array(traj), np.array(ends), np.array(rewards), np.array(times)
    for j, case in enumerate(cases):
        env.reset(options={"case": case})
        alone = [env.unwrapped.episode.last_obs]
        for a in actions[:, j]:
            o, _, te, tr, _ = env.step(a)
            alone.append(o)
            if te or tr:
                break
        n = len(alone)
        np.testing.assert_array_equal(traj[:n, j], np.array(alone))
    # the 500 Hz arm (1250 samples) ended; the next step reset it (next-step autoreset): reward 0
    k = int(np.nonzero(ends[:, 1])[0][0])
    assert k == 1249
    assert not ends[k + 1, 1] and rewards[k + 1, 1] == 0.0 and times[k + 1, 1] == 0.0
    np.testing.assert_allclose(traj[k + 2, 1, 2:6], 0.0, atol=1e-12)              # a new case, at rest
    assert np.abs(traj[k + 1, 1, 2:4]).max() > 1e-6                               # (it was moving)
    assert rewards[k + 1, 0] != 0.0                                                # the others go on
    vec.close()


def test_render_draws_the_arm_without_opengl_and_with_egl(tmp_path):
    e = gym.make("flexsim/FlexibleArm-v0", render_mode="rgb_array").unwrapped
    e.reset(options={"case": "moves-005"})
    from flexsim.envs.drawing import draw_arm

    img = draw_arm(e.episode)
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    blue = np.all(img == (31, 119, 180), axis=-1)
    assert 500 < blue.sum() < 20000                         # the links, drawn
    code = ("import os; os.environ['MUJOCO_GL']='egl'; import gymnasium as gym, flexsim.envs, numpy as np; "
            "e=gym.make('flexsim/FlexibleArm-v0', render_mode='rgb_array'); e.reset(options={'case':'moves-005'}); "
            "img=e.render(); print(img.shape, type(e.unwrapped._renderer).__name__, float(img.std()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-1500:]
    shape, renderer, std = out.stdout.split(") ")[0] + ")", out.stdout.split()[-2], float(out.stdout.split()[-1])
    assert shape == "(480, 480, 3)" and renderer == "Renderer" and std > 5      # MuJoCo's own picture


def test_flexsim_never_imports_gymnasium():
    code = "import sys, flexsim.cli, flexsim.sim.mujoco_loop, flexsim.evaluation; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


def test_example_gym_policies_prints_returns_and_the_baseline_beats_random():
    r = subprocess.run([sys.executable, "examples/gym_policies.py", "--episodes", "1", "--families", "moves"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    returns = {line.split()[0]: float(line.split()[2]) for line in r.stdout.splitlines()[1:]}
    assert returns["recommended"] > 100 * returns["random"]          # both negative: the baseline is far ahead


def test_example_spec_to_recording_runs(tmp_path):
    from flexsim.io.record import read_recording

    out = tmp_path / "s.rrd"
    r = subprocess.run([sys.executable, "examples/spec_to_recording.py", "--out", str(out), "--duration", "1.5"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "stable at 1000 Hz" in r.stdout and out.is_file()
    assert read_recording(out)["/signals/theta1/mujoco"]["rows"] == 1500


def _short_suite(tmp_path, arm_spec, duration_s=0.02, budget="torque_budget_nm = 0.2\n"):
    path = tmp_path / "short.toml"
    path.write_text(f'[suite]\nname = "short"\narm_spec = "{arm_spec}"\nduration_s = {duration_s}\n{budget}'
                    '[[family]]\nname = "m"\nkind = "move"\nmove_time_s = 0.01\n'
                    'moves_deg = [[[30, 60], [31, 61]], [[0, 0], [1, 1]]]\n')
    return str(path)


def test_the_budget_is_the_weaker_motors_where_the_joints_differ(tmp_path):
    """Two amplifiers of different current limits: the action space is bounded by the weaker
    joint's torque (one bound for both; the stronger one's would let the weaker motor be asked for
    torque it cannot give)."""
    (tmp_path / "rig.toml").write_text(f'base = "{ROOT}/models/two_link_rig.toml"\n[arm]\nname = "uneven"\n'
                                       '[actuators]\ncurrent_limit_a = [1.5, 0.75]\n')
    e = gym.make("flexsim/FlexibleArm-v0", suite=_short_suite(tmp_path, tmp_path / "rig.toml", budget="")).unwrapped
    np.testing.assert_allclose(e.action_space.high, [0.75 * 7.1e-3 * 50] * 2, rtol=1e-12)


def test_the_observed_tip_rate_is_the_backward_difference_of_the_observed_tip(env):
    """obs[5] is (v_tip now − v_tip a sample ago) / dt, checked on the observations themselves
    (a finite difference of index 4): a reversed difference reads the tip's rate with its sign
    flipped."""
    push = type("Push", (), {"reset": lambda self, dt: None, "__call__": lambda self, obs: np.array([0.05, 0.0])})()
    out = _episode(env, "moves-005", push, steps=60)                  # a shoulder torque bends the links
    obs, dt = out["obs"], 1e-3
    np.testing.assert_allclose(obs[1:, 5], np.diff(obs[:, 4]) / dt, rtol=1e-12, atol=1e-15)
    assert obs[0, 5] == 0.0 and np.abs(obs[1:, 5]).max() > 1e-4       # at rest, then bending (m/s)


def test_a_reset_after_an_ended_arm_runs_the_cases_it_was_given(tmp_path):
    """A vector arm that ended is restarted on the next step (next-step autoreset) — unless
    ``reset`` came first: then the next step runs the case ``reset`` was given, from its first
    sample, with no second restart."""
    vec = gym.make_vec("flexsim/FlexibleArm-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       suite=_short_suite(tmp_path, ROOT / "models" / "two_link_motors.toml"))
    vec.reset(seed=0, options={"cases": ["m-000", "m-001"]})
    for _ in range(20):                                   # 0.02 s at 1 kHz: both arms end at the 20th step
        _, _, term, trunc, _ = vec.step(np.zeros((2, 2)))
    assert (term | trunc).all()
    obs, infos = vec.reset(options={"cases": ["m-001", "m-000"]})
    assert list(infos["case_id"]) == ["m-001", "m-000"]
    obs, rewards, term, trunc, infos = vec.step(np.zeros((2, 2)))
    assert list(infos["case_id"]) == ["m-001", "m-000"] and np.all(infos["time_s"] == 1e-3)
    assert np.all(rewards != 0.0)                             # a step of the case, not a restart's zero
    vec.close()


def test_the_last_sample_is_the_last_step(tmp_path):
    """An episode of N samples takes exactly N steps: the N-th is truncated, the (N+1)-th refused."""
    e = gym.make("flexsim/FlexibleArm-v0", suite=_short_suite(tmp_path, ROOT / "models" / "two_link_motors.toml")
                 ).unwrapped
    e.reset(options={"case": "m-000"})
    n = e.episode.nsamples
    assert n == 20
    for k in range(n):
        _, _, term, trunc, _ = e.step(np.zeros(2))
        assert not term and trunc == (k == n - 1)
    with pytest.raises(SpecError, match="after the episode ended"):
        e.step(np.zeros(2))
