"""The safe action: what a sim (or a robot's driver) applies to an agent's actuated joints once that agent missed
more deadlines in a row than a held command may cover (moma_ac.deploy.deadline's HOLD / SAFE rule).

Normalised control in [-1, 1] per actuated joint (the tasks' motors apply gear x control):
- zero: no torque (the joints go limp; a standing robot falls).
- damping: -gain x joint velocity, clipped: brakes every actuated joint (the usual "damping mode" of legged robots).
- hold_pose: a PD hold of the joint angles at the tick the safe action began, -pose_gain x (q - q_held) - gain x
  qdot, clipped: every task's actuated joints are hinges with motors, so every task allows it; within the motors'
  strength (a clipped torque cannot hold any load).
"""
from __future__ import annotations

import numpy as np

from moma_ac.util.errors import MomaError

SAFE_ACTIONS = ("zero", "damping", "hold_pose")
DAMPING_GAIN = 0.1  # control per rad/s: full torque against 10 rad/s
POSE_GAIN = 1.0  # control per rad of error: full torque at about 57 degrees off


class SafeAction:
    """One agent's safe action. `qpos_adr` / `qvel_adr`: each actuated joint's address in MuJoCo's qpos / qvel
    (moma_ac.core.testbed's joint_addresses, by joint name)."""

    def __init__(self, kind: str, actuated_joints, qpos_adr: dict, qvel_adr: dict, gain: float = DAMPING_GAIN,
                 pose_gain: float = POSE_GAIN):
        if kind not in SAFE_ACTIONS:
            raise MomaError(f"safe_action must be one of {', '.join(SAFE_ACTIONS)}, got {kind!r}")
        if not (np.isfinite(gain) and gain >= 0 and np.isfinite(pose_gain) and pose_gain >= 0):
            raise MomaError(f"safe action gains must be finite and >= 0, got {gain!r}, {pose_gain!r}")
        missing = [j for j in actuated_joints if j not in qpos_adr or j not in qvel_adr]
        if missing:
            raise MomaError(f"safe action: no joint address for {missing}")
        self.kind, self.gain, self.pose_gain = kind, float(gain), float(pose_gain)
        self._q = np.array([qpos_adr[j] for j in actuated_joints], dtype=np.int64)
        self._v = np.array([qvel_adr[j] for j in actuated_joints], dtype=np.int64)
        self.held_pose: np.ndarray | None = None

    def engage(self, qpos: np.ndarray) -> None:
        """The safe action begins at this state: hold_pose keeps these joint angles."""
        self.held_pose = np.asarray(qpos, dtype=np.float64)[self._q].copy()

    def __call__(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """The control of this tick, [act_dim] in [-1, 1]."""
        if self.kind == "zero":
            return np.zeros(len(self._q))
        u = -self.gain * np.asarray(qvel, dtype=np.float64)[self._v]
        if self.kind == "hold_pose":
            if self.held_pose is None:
                self.engage(qpos)
            u = u - self.pose_gain * (np.asarray(qpos, dtype=np.float64)[self._q] - self.held_pose)
        return np.clip(u, -1.0, 1.0)
