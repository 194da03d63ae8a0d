"""IND MO-TD3 baseline: every agent its own omega-conditioned MO-TD3 (actor and twin vector critics) on
its local observation and action only. Nothing is shared: no trunk, no centralised critic.
With one agent it is exactly MOMA-TD3 (same construction, same batch)."""
from __future__ import annotations

import torch
import torch.nn as nn

from moma_ac.core.algos.moma_td3 import MOMATD3, TD3Config, explore


class IndependentActors(nn.Module):
    """Team view over per-agent actors, with the MultiHeadActor interface the trainer and bundles use."""

    def __init__(self, actors):
        super().__init__()
        self.actors = nn.ModuleList(actors)
        self.act_dims = tuple(a.act_dims[0] for a in actors)
        self.act_dim, self.hidden = max(self.act_dims), actors[0].hidden

    @property
    def n_agents(self) -> int:
        return len(self.actors)

    def agent_modules(self, i: int):
        return self.actors[i].agent_modules(0)

    def forward_agent(self, obs_i: torch.Tensor, w: torch.Tensor, i: int) -> torch.Tensor:
        return self.actors[i].forward_agent(obs_i, w, 0)

    def forward(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        out = obs.new_zeros(obs.shape[0], self.n_agents, self.act_dim)
        for i, a in enumerate(self.act_dims):
            out[:, i, :a] = self.forward_agent(obs[:, i], w, i)
        return out


class INDMOTD3:
    name = "ind-td3"

    def __init__(self, obs_dim: int, act_dims: tuple[int, ...], n_objectives: int, config: TD3Config,
                 generator: torch.Generator | None = None, device: torch.device | str = "cpu"):
        self.cfg, self.act_dims, self.device = config, tuple(act_dims), torch.device(device)
        self.learners = [MOMATD3(obs_dim, (a,), n_objectives, config, generator, device) for a in act_dims]
        self.actor = IndependentActors([l.actor for l in self.learners])
        mask = torch.zeros(len(act_dims), max(act_dims))
        for i, a in enumerate(act_dims):
            mask[i, :a] = 1
        self.action_mask, self.generator = mask.to(self.device), generator

    @property
    def n_updates(self) -> int:
        return self.learners[0].n_updates

    @n_updates.setter
    def n_updates(self, value: int) -> None:
        for learner in self.learners:
            learner.n_updates = value

    def local_batch(self, b: dict[str, torch.Tensor], i: int) -> dict[str, torch.Tensor]:
        """Agent i's view of a joint transition: its own observation and action only."""
        a = self.act_dims[i]
        return {"obs": b["obs"][:, i:i + 1], "next_obs": b["next_obs"][:, i:i + 1],
                "actions": b["actions"][:, i:i + 1, :a], "reward": b["reward"], "terminated": b["terminated"],
                "w": b["w"]}

    def update(self, b: dict[str, torch.Tensor]) -> dict:
        out = {}
        for i, learner in enumerate(self.learners):
            out.update({f"agent{i}/{k}": v for k, v in learner.update(self.local_batch(b, i)).items()})
        return out

    def act(self, obs, w, noise_std: float = 0.0) -> torch.Tensor:
        return explore(self.actor, obs, w, noise_std, self.action_mask, self.generator)

    def modules(self) -> dict[str, torch.nn.Module]:
        return {f"agent{i}_{k}": m for i, l in enumerate(self.learners) for k, m in l.modules().items()}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {f"agent{i}_{k}": o for i, l in enumerate(self.learners) for k, o in l.optimizers().items()}
