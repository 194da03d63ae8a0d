"""Pure conversions between MOMA arrays and the joint fields of the stack's messages (no ROS import).

Observation message of agent i (moma_interfaces/AgentObservation, JointState's field names): `name` = the joints it observes (own, neighbours, root, first-appearance
order), `position`/`velocity` = their qpos/qvel, NaN where MaMuJoCo does not observe that field.
The policy side rebuilds the actor input from the names by the bundle's observation spec, so the
message order is free and a message for another agent (other joints) is refused.
"""
from __future__ import annotations

from array import array

import numpy as np

from moma_ac.util.errors import MomaError
from moma_ac.deploy.taskspec import AgentSpec, check_observation, clip_bounds, clip_observation


def observation_fields(spec: AgentSpec, joint_qpos: dict[str, float], joint_qvel: dict[str, float]):
    """(names, position, velocity) for agent `spec` from per-joint qpos/qvel values."""
    names = spec.observed_joints
    fields = set(spec.observation)
    pos = np.array([joint_qpos[j] if (j, "position") in fields else np.nan for j in names], dtype=np.float64)
    vel = np.array([joint_qvel[j] if (j, "velocity") in fields else np.nan for j in names], dtype=np.float64)
    return list(names), pos, vel


class ObservationEncoder:
    """Sim side, per agent: `observation_fields` as two precomputed gathers from qpos/qvel (no dicts per step)."""

    def __init__(self, spec: AgentSpec, qpos_adr: dict[str, int], dof_adr: dict[str, int]):
        self.names = list(spec.observed_joints)
        fields = set(spec.observation)
        self._qpos = np.array([qpos_adr[j] for j in self.names], dtype=np.int64)
        self._qvel = np.array([dof_adr[j] for j in self.names], dtype=np.int64)
        self._pos_seen = np.array([(j, "position") in fields for j in self.names])
        self._vel_seen = np.array([(j, "velocity") in fields for j in self.names])

    def encode(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """-> (position, velocity) float64 arrays aligned with `self.names`, NaN where not observed."""
        return (np.where(self._pos_seen, qpos[self._qpos], np.nan),
                np.where(self._vel_seen, qvel[self._qvel], np.nan))


class ObservationDecoder:
    """Builds agent i's padded actor input from a JointState's (name, position, velocity)."""

    def __init__(self, spec: AgentSpec, input_dim: int):
        self.spec, self.input_dim = spec, input_dim
        self._bounds = clip_bounds(spec)  # the manifest's clip, as every other path applies it
        self._cache_names: tuple | None = None
        self._cache_index: tuple[np.ndarray, np.ndarray] | None = None

    def _index(self, names) -> tuple[np.ndarray, np.ndarray]:
        key = tuple(names)
        if key != self._cache_names:  # names rarely change: resolve them once
            where = {n: k for k, n in enumerate(key)}
            if len(where) != len(key):
                raise MomaError("observation has duplicate joint names")
            missing = [j for j in self.spec.observed_joints if j not in where]
            if missing:
                raise MomaError(f"observation lacks joints {missing} of {self.spec.name}")
            rows = np.array([where[j] for j, _ in self.spec.observation], dtype=np.int64)
            is_vel = np.array([f == "velocity" for _, f in self.spec.observation])
            self._cache_names, self._cache_index = key, (rows, is_vel)
        return self._cache_index

    def decode(self, names, position, velocity) -> np.ndarray:
        """-> float32 [input_dim]; raises MomaError for missing joints, wrong lengths, non-finite values.
        Per message (the policy node's hot path): ufuncs called directly, no np.all/np.clip wrappers."""
        n = len(names)
        if len(position) != n or len(velocity) != n:
            raise MomaError(f"observation has {n} names but {len(position)} positions and {len(velocity)} velocities")
        rows, is_vel = self._index(names)
        pos, vel = as_float64(position), as_float64(velocity)
        values = check_observation(np.where(is_vel, vel[rows], pos[rows]))
        out = np.zeros(self.input_dim, dtype=np.float32)
        out[: len(values)] = clip_observation(values, self._bounds)
        return out


def as_float64(values) -> np.ndarray:
    """A JointState float64[] field (array.array('d') as rclpy delivers it, or any sequence) as a float64
    array, without a copy where the buffer allows."""
    if getattr(values, "typecode", None) == "d":
        return np.frombuffer(values, dtype=np.float64)
    return np.asarray(values, dtype=np.float64)


def to_float64_field(values: np.ndarray) -> array:
    """numpy -> array.array('d'): what a generated float64[] setter stores without checking every element."""
    return array("d", np.asarray(values, dtype=np.float64).tobytes())


def validate_action(effort, names, spec: AgentSpec) -> np.ndarray:
    """Check an action message against agent `spec`: names (if given) equal its actuated joints, right
    length, finite. Returns torques clipped to [-1, 1]; raises MomaError naming the problem."""
    e = as_float64(effort)
    if names and tuple(names) != spec.actuated_joints:
        raise MomaError(f"action joint names {list(names)} are not {list(spec.actuated_joints)}")
    if e.shape != (spec.act_dim,):
        raise MomaError(f"action has {e.size} efforts, expected {spec.act_dim}")
    if not np.isfinite(e).all():
        raise MomaError("action has NaN/inf efforts")
    return np.minimum(np.maximum(e, -1.0), 1.0)


def preference_key(omega) -> tuple[float, ...]:
    """The omega an answer carries (AgentAction.preference, float32) as a hashable key: every agent converts the
    same validated omega to float32 identically, so the sim checks agreement by equality."""
    return tuple(np.asarray(omega, dtype=np.float32).tolist())


class JointStateEncoder:
    """Sim side, the whole robot (sensor_msgs/JointState on joint_states): every hinge and slide joint of a MuJoCo
    model in qpos order (the root joints too: rootx, rootz, rooty), with position, velocity and effort. Effort is
    MuJoCo's actuator force on the joint (qfrc_actuator: gear x control for the tasks' motors; N.m on a hinge, N on
    a slide, 0 on an unactuated joint), as applied in the step that led to the current state (0 after a reset)."""

    HINGE_OR_SLIDE = (2, 3)  # mjtJoint's mjJNT_SLIDE, mjJNT_HINGE

    def __init__(self, model):
        joints = [j for j in range(model.njnt) if int(model.jnt_type[j]) in self.HINGE_OR_SLIDE]
        joints.sort(key=lambda j: int(model.jnt_qposadr[j]))
        self.names = [model.joint(j).name for j in joints]
        self._qpos = np.array([model.jnt_qposadr[j] for j in joints], dtype=np.int64)
        self._dof = np.array([model.jnt_dofadr[j] for j in joints], dtype=np.int64)

    def encode(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-> (position, velocity, effort) float64 arrays aligned with `self.names`, from MuJoCo's data."""
        return data.qpos[self._qpos], data.qvel[self._dof], data.qfrc_actuator[self._dof]
