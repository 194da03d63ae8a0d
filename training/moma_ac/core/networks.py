"""Networks: the shared multi-headed preference-conditioned actor and ensembles of vector critics."""
from __future__ import annotations

import math

import torch
import torch.nn as nn


def fp32_outputs():
    """Output layers stay fp32 under a bf16 autocast: Q values of hundreds and actions near tanh's
    saturation need more than bf16's 8 mantissa bits; the hidden layers are where the FLOPs are."""
    return torch.autocast("cpu", enabled=False)


def mlp_trunk(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers, last = [], in_dim
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    return nn.Sequential(*layers)


@torch.no_grad()
def load_linears(modules, layers) -> None:
    """Copy numpy (weight [out, in], bias [out]) pairs into nn.Linear modules, in order: a bundle's layers
    into a trunk's Linears (`list(trunk)[::2]`: mlp_trunk alternates Linear, ReLU) and the heads."""
    for m, (w, b) in zip(modules, layers, strict=True):
        m.weight.copy_(torch.from_numpy(w))
        m.bias.copy_(torch.from_numpy(b))


def agent_action(trunk: nn.Module, head: nn.Linear, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """pi_i(o_i, w) = tanh(head_i(trunk([o_i, w]))). obs: [B, obs_dim], w: [B, d] -> [B, act_i].

    The one definition of an agent's action: the training actor and a loaded bundle both call it,
    which is what makes their actions bit-identical (agent_modules: a loaded bundle's agent as torch modules).
    (deploy.bundle.AgentPolicy, the Python call and the policy node's hot path, computes the same layers in
    numpy; tests keep it equal to this to float32 round-off.)
    """
    return torch.tanh(head(trunk(torch.cat([obs, w], dim=-1))))


def agent_modules(policy) -> tuple[nn.Sequential, nn.Linear]:
    """(trunk, head) torch modules (eval mode) holding a loaded bundle agent's layers (deploy.bundle.AgentPolicy:
    numpy only): agent_action(trunk, head, obs, w) on its `inputs(obs, omega)` is the training actor's
    forward_agent bit for bit. What evaluation (core.evaluation.bundle_team_policy), the ONNX export and
    distillation run a bundle's agent with."""
    layers = policy.layers
    trunk = mlp_trunk(layers[0][0].shape[1], tuple(w.shape[0] for w, _ in layers[:-1]))
    head = nn.Linear(layers[-1][0].shape[1], layers[-1][0].shape[0])
    load_linears([*list(trunk)[::2], head], layers)
    return trunk.eval(), head.eval()


class MultiHeadActor(nn.Module):
    """Shared trunk on [padded o_i, w], one tanh head per agent (heads sized to each agent's actions)."""

    def __init__(self, obs_dim: int, act_dims: tuple[int, ...], n_objectives: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        self.obs_dim, self.act_dims, self.n_objectives, self.hidden = obs_dim, tuple(act_dims), n_objectives, tuple(hidden)
        self.act_dim = max(act_dims)
        self.trunk = mlp_trunk(obs_dim + n_objectives, hidden)
        self.heads = nn.ModuleList(nn.Linear(hidden[-1], a) for a in act_dims)

    @property
    def n_agents(self) -> int:
        return len(self.act_dims)

    def forward(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """obs: [B, n, obs_dim], w: [B, d] -> actions [B, n, act_dim], zero beyond each agent's act dim."""
        B, n, _ = obs.shape
        x = self.trunk(torch.cat([obs, w.unsqueeze(1).expand(B, n, w.shape[-1])], dim=-1))  # one trunk call
        out = obs.new_zeros(B, n, self.act_dim)
        with fp32_outputs():
            x = x.float()
            for i, head in enumerate(self.heads):  # n <= 6 small GEMMs
                out[:, i, : self.act_dims[i]] = torch.tanh(head(x[:, i]))
        return out

    def agent_modules(self, i: int) -> tuple[nn.Module, nn.Linear]:
        """(trunk, head) of agent i: what its bundle file holds."""
        return self.trunk, self.heads[i]

    def forward_agent(self, obs_i: torch.Tensor, w: torch.Tensor, i: int) -> torch.Tensor:
        """Agent i alone: obs_i [B, obs_dim], w [B, d] -> [B, act_i]. What a bundle for agent i computes."""
        return agent_action(self.trunk, self.heads[i], obs_i, w)


class EnsembleLinear(nn.Module):
    """C independent linear layers applied in one batched matmul: x [C, B, in] -> [C, B, out]."""

    def __init__(self, n_members: int, in_dim: int, out_dim: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default init
        self.weight = nn.Parameter(torch.empty(n_members, in_dim, out_dim).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_members, 1, out_dim).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class VectorCritics(nn.Module):
    """C centralised vector critics Q_c(o, a, w) -> R^d, fused into one ensemble (C = 2 for TD3)."""

    def __init__(self, in_dim: int, n_objectives: int, n_critics: int = 2, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        self.n_critics = n_critics
        dims = (in_dim, *hidden)
        self.layers = nn.ModuleList(EnsembleLinear(n_critics, a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.out = EnsembleLinear(n_critics, dims[-1], n_objectives)

    @staticmethod
    def inputs(obs: torch.Tensor, actions: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """obs [B, n, o], actions [B, n, a], w [B, d] -> critic input [B, n*o + n*a + d]."""
        return torch.cat([obs.flatten(1), actions.flatten(1), w], dim=1)

    def forward(self, x: torch.Tensor, members: int | None = None) -> torch.Tensor:
        """x [B, in] (shared by all members) -> [C, B, d]; `members=k` evaluates only the first k critics."""
        k = self.n_critics if members is None else members
        h = x.unsqueeze(0).expand(k, *x.shape)
        for layer in self.layers:
            h = torch.relu(torch.baddbmm(layer.bias[:k], h, layer.weight[:k]))
        with fp32_outputs():
            return torch.baddbmm(self.out.bias[:k], h.float(), self.out.weight[:k])
