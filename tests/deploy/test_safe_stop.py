"""The safe action (moma_ac.deploy.safe_stop, issue 37 item 5): zero, damping and hold_pose on one agent's
actuated joints, checked by hand-computed controls."""
import numpy as np
import pytest

from moma_ac.deploy.safe_stop import SAFE_ACTIONS, SafeAction
from moma_ac.util.errors import MomaError

JOINTS = ("thigh", "leg")
QPOS = {"rootx": 0, "thigh": 3, "leg": 4, "foot": 5}
QVEL = {"rootx": 0, "thigh": 3, "leg": 4, "foot": 5}


def state(q_thigh, q_leg, v_thigh, v_leg):
    qpos, qvel = np.zeros(6), np.zeros(6)
    qpos[[3, 4]], qvel[[3, 4]] = (q_thigh, q_leg), (v_thigh, v_leg)
    qpos[5], qvel[5] = 9.0, 9.0  # another agent's joint: never read
    return qpos, qvel


def test_zero_is_no_torque_whatever_the_state():
    s = SafeAction("zero", JOINTS, QPOS, QVEL)
    assert s(*state(1.0, -1.0, 5.0, -5.0)).tolist() == [0.0, 0.0]


def test_damping_opposes_each_actuated_joint_s_velocity_clipped_to_the_action_range():
    s = SafeAction("damping", JOINTS, QPOS, QVEL, gain=0.1)
    assert np.allclose(s(*state(0.3, 0.0, 2.0, -4.0)), [-0.2, 0.4])
    assert s(*state(0.0, 0.0, 50.0, -50.0)).tolist() == [-1.0, 1.0]  # clipped


def test_hold_pose_pulls_back_to_the_angles_it_engaged_at():
    s = SafeAction("hold_pose", JOINTS, QPOS, QVEL, gain=0.1, pose_gain=1.0)
    s.engage(state(0.5, -0.2, 0.0, 0.0)[0])
    assert np.allclose(s(*state(0.5, -0.2, 0.0, 0.0)), [0.0, 0.0])  # at the held pose, at rest: no torque
    assert np.allclose(s(*state(0.7, -0.2, 1.0, 0.0)), [-0.2 - 0.1, 0.0])  # 0.2 rad off and moving away
    fresh = SafeAction("hold_pose", JOINTS, QPOS, QVEL)
    assert np.allclose(fresh(*state(0.1, 0.1, 0.0, 0.0)), [0.0, 0.0])  # engages at its first call


def test_a_bad_kind_gain_or_joint_is_one_clear_error():
    with pytest.raises(MomaError, match="safe_action must be one of zero, damping, hold_pose"):
        SafeAction("brake", JOINTS, QPOS, QVEL)
    with pytest.raises(MomaError, match="gains must be finite"):
        SafeAction("damping", JOINTS, QPOS, QVEL, gain=float("nan"))
    with pytest.raises(MomaError, match="no joint address"):
        SafeAction("damping", ("knee",), QPOS, QVEL)
    assert SAFE_ACTIONS == ("zero", "damping", "hold_pose")
