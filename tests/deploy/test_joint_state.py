"""Message conversions (pure, no ROS): the sim's JointState fields round-trip to the actor input."""
import numpy as np
import pytest

from moma_ac.core import testbed
from moma_ac.util.errors import MomaError
from moma_ac.deploy.joint_state import (ObservationDecoder, ObservationEncoder, observation_fields, preference_key,
                                 validate_action)


@pytest.mark.parametrize("task", ["HalfCheetah-2x3", "HalfCheetah-6x1", "Hopper-3x1", "Walker2d-2x3"])
def test_round_trip_equals_env_observation(task):
    env = testbed.make(task)
    env.reset_arrays(seed=3)
    rng = np.random.default_rng(0)
    s = env.spec
    decoders = [ObservationDecoder(a, s.obs_dim) for a in s.agents]
    for _ in range(30):
        obs, *_ = env.step_arrays(rng.uniform(-1, 1, (s.n_agents, s.act_dim)) * 2)
        qpos, qvel = env.joint_values()
        for i, a in enumerate(s.agents):
            names, pos, vel = observation_fields(a, qpos, qvel)
            fast = ObservationEncoder(a, *env.joint_addresses())  # what the sim node publishes
            fpos, fvel = fast.encode(*env.raw_state())
            assert fast.names == names
            np.testing.assert_array_equal(fpos, pos)
            np.testing.assert_array_equal(fvel, vel)
            perm = rng.permutation(len(names))  # message order does not matter
            got = decoders[i].decode([names[k] for k in perm], pos[perm], vel[perm])
            np.testing.assert_array_equal(got, obs[i].astype(np.float32))


def test_unobserved_fields_are_nan():
    a = testbed.task_spec("HalfCheetah-2x3").agents[0]
    names, pos, vel = observation_fields(a, {j: 1.0 for j in a.observed_joints}, {j: 2.0 for j in a.observed_joints})
    k = names.index("rootx")
    assert np.isnan(pos[k]) and vel[k] == 2.0  # MaMuJoCo hides rootx position
    k = names.index("fthigh")  # neighbour: position only
    assert pos[k] == 1.0 and np.isnan(vel[k])


def test_decoder_rejects_bad_messages():
    s = testbed.task_spec("HalfCheetah-2x3")
    dec = ObservationDecoder(s.agents[0], s.obs_dim)
    names, pos, vel = observation_fields(s.agents[0], {j: 0.1 for j in s.agents[0].observed_joints},
                                         {j: 0.2 for j in s.agents[0].observed_joints})
    with pytest.raises(MomaError, match="lacks joints"):
        dec.decode(names[1:], pos[1:], vel[1:])
    with pytest.raises(MomaError, match="positions"):
        dec.decode(names, pos[:-1], vel)
    bad = pos.copy()
    bad[names.index("bfoot")] = np.inf
    with pytest.raises(MomaError, match="NaN/inf"):
        dec.decode(names, bad, vel)
    other = observation_fields(s.agents[1], {j: 0.1 for j in s.agents[1].observed_joints},
                               {j: 0.2 for j in s.agents[1].observed_joints})
    with pytest.raises(MomaError, match="lacks joints"):
        dec.decode(*other)  # agent 1's message is not agent 0's observation


def test_validate_action():
    a = testbed.task_spec("HalfCheetah-2x3").agents[1]
    np.testing.assert_array_equal(validate_action([2.0, -0.5, -9.0], list(a.actuated_joints), a), [1.0, -0.5, -1.0])
    for effort, names, msg in [([0.1, 0.2], [], "expected 3"), ([np.nan, 0, 0], [], "NaN"),
                               ([0, 0, 0], ["bthigh", "bshin", "bfoot"], "not")]:
        with pytest.raises(MomaError, match=msg):
            validate_action(effort, names, a)


def test_preference_key_is_the_float32_omega():
    assert preference_key(np.array([0.9, 0.1])) == preference_key(np.array([0.9, 0.1], dtype=np.float32))
    assert preference_key([0.25, 0.75]) == (0.25, 0.75)
    assert preference_key([0.3, 0.7]) == (float(np.float32(0.3)), float(np.float32(0.7)))
