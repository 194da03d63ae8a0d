"""What a task is to a deployed team: each agent's observation (joint, field), actuated joints and clips, and
the padded sizes the shared actor uses. Built by core.testbed from the MuJoCo model; stored in every bundle."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgentSpec:
    """What one agent sees and drives. Goes into bundles and ROS messages."""

    name: str
    actuated_joints: tuple[str, ...]
    observation: tuple[tuple[str, str], ...]  # ordered (joint, field), field in {"position", "velocity"}
    clip: tuple[tuple[float, float], ...]  # per observation entry (low, high); MaMuJoCo clips Hopper velocities

    @property
    def obs_dim(self) -> int:
        return len(self.observation)

    @property
    def act_dim(self) -> int:
        return len(self.actuated_joints)

    @property
    def observed_joints(self) -> tuple[str, ...]:
        """Joints in first-appearance order (own, neighbours, root), each once."""
        return tuple(dict.fromkeys(j for j, _ in self.observation))


@dataclass(frozen=True)
class TaskSpec:
    """A task as its team sees it: objectives, one AgentSpec per agent, the padded observation and action sizes
    of the shared actor, the control period and the episode cap."""

    task_id: str
    objectives: tuple[str, ...]
    agents: tuple[AgentSpec, ...]
    obs_dim: int  # padded: the largest local observation
    act_dim: int  # padded: the largest local action
    control_dt: float
    max_episode_steps: int

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def n_objectives(self) -> int:
        return len(self.objectives)

    @property
    def act_dims(self) -> tuple[int, ...]:
        return tuple(a.act_dim for a in self.agents)


NONFINITE_OBSERVATION = "observation has NaN/inf in an observed field"
OVERFLOW_OBSERVATION = "observation has a value beyond float32's range (inf to the network) in an observed field"
NONNUMERIC_OBSERVATION = "observation values are not numbers"
FLOAT32_MAX = float(np.finfo(np.float32).max)


def check_observation(values) -> np.ndarray:
    """`values` as an array, or the MomaError every path raises (AgentPolicy.inputs, OnnxAgent, the policy node's
    ObservationDecoder): not numbers, NaN/inf, or a magnitude float32 cannot hold (finite in float64, inf once cast
    for the network: NaN actions). Refused before the clip, so every path refuses the same observations."""
    from moma_ac.util.errors import MomaError

    arr = np.asarray(values)
    if arr.dtype.kind not in "iuf":
        raise MomaError(NONNUMERIC_OBSERVATION)
    if not np.less_equal(np.abs(arr), FLOAT32_MAX).all():  # False for NaN too: one pass in the common case
        raise MomaError(NONFINITE_OBSERVATION if not np.isfinite(arr).all() else OVERFLOW_OBSERVATION)
    return arr


def clip_bounds(spec: AgentSpec) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float64 [obs_dim]: the observation clip of `spec` (a bundle's manifest `observation_clip`; None
    or inf = unbounded). The one source of the clip: ObservationDecoder (the policy node), AgentPolicy.inputs
    (AgentPolicy.__call__, evaluation) and the ONNX graph's constants (core.onnx_export) all take it from here."""
    bounds = np.array([[-np.inf if lo is None else lo, np.inf if hi is None else hi] for lo, hi in spec.clip],
                      dtype=np.float64).reshape(-1, 2)
    return np.ascontiguousarray(bounds[:, 0]), np.ascontiguousarray(bounds[:, 1])


def clip_observation(values: np.ndarray, bounds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """values [..., obs_dim] clipped to clip_bounds' (low, high), elementwise: min(max(x, low), high). float64 and
    float32 inputs agree after rounding to float32 (rounding is monotone), so every path gives the same input."""
    return np.minimum(np.maximum(values, bounds[0]), bounds[1])
