"""What a task is to a deployed team: each agent's observation (joint, field), actuated joints and clips, and
the padded sizes the shared actor uses. Built by core.testbed from the MuJoCo model; stored in every bundle."""
from __future__ import annotations

from dataclasses import dataclass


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
