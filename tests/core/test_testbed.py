import numpy as np
import pytest

from moma_ac.core import testbed
from moma_ac.util.errors import MomaError

ALL = list(testbed.TASKS)


@pytest.fixture(scope="module", params=ALL)
def env(request):
    e = testbed.make(request.param, seed=0, max_episode_steps=60)
    yield e
    e.close()


def test_spaces_and_padding(env):
    s = env.spec
    assert s.obs_dim == max(a.obs_dim for a in s.agents)
    obs, _ = env.reset(seed=1)
    for i, agent in enumerate(env.possible_agents):
        assert env.observation_space(agent).shape == (s.obs_dim,)
        assert env.action_space(agent).shape == (s.agents[i].act_dim,)
        assert env.reward_space(agent).shape == (s.n_objectives,)
        assert obs[agent].shape == (s.obs_dim,)
        assert np.all(obs[agent][s.agents[i].obs_dim:] == 0.0)  # zero padding
    # every actuator is driven by exactly one agent
    joints = [j for a in s.agents for j in a.actuated_joints]
    assert len(joints) == len(set(joints)) == env.gym_env.action_space.shape[0]


def test_local_observations_equal_mamujoco(env):
    rng = np.random.default_rng(0)
    env.reset_arrays(seed=2)
    s = env.spec
    for _ in range(40):
        obs, _, term, trunc = env.step_arrays(rng.uniform(-1, 1, (s.n_agents, s.act_dim)))
        ref = env.mamujoco._get_obs()  # MaMuJoCo's own build_obs on the same MuJoCo data
        for i, a in enumerate(env.possible_agents):
            np.testing.assert_array_equal(obs[i, : s.agents[i].obs_dim], ref[a])
        if term or trunc:
            break


def test_shared_reward_vector_is_copied(env):
    env.reset(seed=0)
    acts = {a: env.action_space(a).sample() for a in env.possible_agents}
    _, rewards, _, _, _ = env.step(acts)
    vals = list(rewards.values())
    assert all(v.shape == (env.spec.n_objectives,) for v in vals)
    assert all(np.array_equal(v, vals[0]) for v in vals)
    if len(vals) > 1:
        vals[0][0] += 123.0
        assert vals[1][0] != vals[0][0]  # agents do not share one array object


def test_every_decomposition_steps_and_ends(env):
    env.reset(seed=0)
    for t in range(1, 61):
        acts = {a: env.action_space(a).sample() for a in env.possible_agents}
        _, _, term, trunc, _ = env.step(acts)
        if any(term.values()) or any(trunc.values()):
            break
    assert any(term.values()) or (t == 60 and all(trunc.values()))
    assert env.agents == []


def test_hopper_terminates_on_fall():
    e = testbed.make("Hopper-3x1", seed=0)
    e.reset_arrays(seed=0)
    for t in range(1000):
        _, _, term, trunc = e.step_arrays(np.ones((3, 1)))
        if term:
            break
    assert term and not trunc and t < 999


def test_three_objective_hopper():
    s = testbed.task_spec("Hopper-3x1-3obj")
    assert s.n_objectives == 3 and len(s.objectives) == 3


def test_observation_spec_names_real_joints():
    e = testbed.make("HalfCheetah-2x3")
    model = e.gym_env.unwrapped.model
    names = {model.joint(j).name for j in range(model.njnt)}
    a0 = e.spec.agents[0]
    assert a0.actuated_joints == ("bthigh", "bshin", "bfoot")
    assert set(a0.observed_joints) <= names
    assert ("rootx", "position") not in a0.observation  # MaMuJoCo hides the absolute x position
    assert a0.observation[-3:] == (("rootx", "velocity"), ("rootz", "velocity"), ("rooty", "velocity"))


def test_unknown_task():
    with pytest.raises(MomaError, match="unknown task id"):
        testbed.make("HalfCheetah-9x9")


def test_seeded_reset_is_deterministic():
    a, b = testbed.make("Walker2d-2x3"), testbed.make("Walker2d-2x3")
    np.testing.assert_array_equal(a.reset_arrays(seed=7), b.reset_arrays(seed=7))


@pytest.mark.parametrize("task_id", ["HalfCheetah-2x3", "Hopper-3x1"])
def test_step_arrays_equals_the_wrapped_mo_gymnasium_env(task_id):
    """step_arrays steps the unwrapped env and keeps the time limit itself: same returns, flags, states
    as MO-Gymnasium's wrapped env (TimeLimit, OrderEnforcing), step for step, across two episodes."""
    env = testbed.make(task_id, max_episode_steps=40)
    with pytest.raises(MomaError, match="before the first reset"):
        testbed.make(task_id).step_arrays(np.zeros((env.spec.n_agents, env.spec.act_dim)))
    rng = np.random.default_rng(0)
    for episode in range(2):
        env.reset_arrays(seed=episode)
        qpos = env.raw_state()[0].copy()
        ref_env = testbed.make(task_id, max_episode_steps=40).gym_env  # stepped through its wrappers
        ref_env.reset(seed=episode)
        np.testing.assert_array_equal(ref_env.unwrapped.data.qpos, qpos)
        for t in range(60):
            a = rng.uniform(-1, 1, (env.spec.n_agents, env.spec.act_dim))
            _, r, term, trunc = env.step_arrays(a)
            _, r_ref, term_ref, trunc_ref, _ = ref_env.step(env._global_action.copy())
            np.testing.assert_array_equal(r, np.asarray(r_ref, dtype=np.float64))
            assert (term, trunc) == (term_ref, trunc_ref), t
            np.testing.assert_array_equal(env.raw_state()[0], ref_env.unwrapped.data.qpos)
            if term or trunc:
                assert t == 39 or term
                break


# The reward vectors written out from MO-Gymnasium v5's definitions (not from moma_ac's task table): per robot,
# the objective names in order and each objective from the physics state and the action. h = healthy reward
# (1 while the episode goes on, 0 on the step that ends it: terminate_when_unhealthy), sq = sum(a^2) over
# every actuator, v = (x_after - x_before) / dt of the root, z = 10 * (root height - initial root height).
EXPECTED_REWARDS = {
    "HalfCheetah": (("forward_velocity", "control_cost"), lambda v, z, sq, h: [v, -sq]),
    "Walker2d": (("forward_velocity", "control_cost"), lambda v, z, sq, h: [v + h, -sq + h]),
    "Hopper": (("forward_velocity", "jump_height"), lambda v, z, sq, h: [v - 1e-3 * sq + h, z - 1e-3 * sq + h]),
    "Hopper-3obj": (("forward_velocity", "jump_height", "control_cost"), lambda v, z, sq, h: [v + h, z + h, -sq + h]),
}


@pytest.mark.parametrize("task_id", sorted(testbed.TASKS))
def test_every_objective_equals_its_definition_from_physics_and_action(task_id):
    robot = task_id.split("-")[0] + ("-3obj" if task_id.endswith("-3obj") else "")
    names, expected = EXPECTED_REWARDS[robot]
    env = testbed.make(task_id)
    assert env.spec.objectives == names and env.reward_space(env.possible_agents[0]).shape == (len(names),)
    core = env.gym_env.unwrapped
    data, dt = core.data, core.model.opt.timestep * core.frame_skip  # MuJoCo's own step length
    z0 = float(core.init_qpos[1])
    rng = np.random.default_rng(3)
    env.reset_arrays(seed=3)
    mask = np.zeros((env.spec.n_agents, env.spec.act_dim))
    for i, a in enumerate(env.spec.act_dims):
        mask[i, :a] = 1
    for _ in range(60):
        action = (rng.uniform(-1, 1, mask.shape) * mask).astype(np.float32)
        x_before = float(data.qpos[0])
        _, r, term, trunc = env.step_arrays(action)
        v, z = (float(data.qpos[0]) - x_before) / dt, 10 * (float(data.qpos[1]) - z0)
        want = expected(v, z, float((action.astype(np.float64) ** 2).sum()), 0.0 if term else 1.0)
        np.testing.assert_allclose(r, want, rtol=1e-5, atol=1e-4, err_msg=f"{task_id}: {names}")
        if term or trunc:
            env.reset_arrays(seed=4)
