"""The testbed env as the ecosystem's API (issue 41): a PettingZoo ParallelEnv with MOMAland's vector rewards,
checked by pettingzoo's own parallel_api_test."""
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import moma_ac


@pytest.mark.parametrize("task", ["HalfCheetah-2x3", "Hopper-3x1"])
def test_pettingzoos_parallel_api_test_passes(task, capsys):
    env = moma_ac.make_env(task, max_episode_steps=60)
    parallel_api_test(env, num_cycles=100)
    assert "Passed Parallel API test" in capsys.readouterr().out
    assert env.unwrapped is env


def test_rewards_are_vectors_in_the_reward_space():
    env = moma_ac.make_env("HalfCheetah-2x3")
    obs, _ = env.reset(seed=0)
    for name in env.agents:
        assert env.observation_space(name).contains(obs[name])
    _, rewards, _, _, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
    for name, r in rewards.items():
        space = env.reward_space(name)
        assert space is env.reward_spaces[name] and r.shape == space.shape == (2,) and np.isfinite(r).all()
    assert env.state().shape == (env.unwrapped._data.qpos.size + env.unwrapped._data.qvel.size,)
