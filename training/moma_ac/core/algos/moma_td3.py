"""MOMA-TD3: centralised twin vector critics, shared multi-headed omega-conditioned actor.

Paper rules, each a small function below:
- target: of the two target critics take the one whose omega-scalarised value is lower, as a whole vector;
- clipped target-policy noise; delayed actor and target updates (policy_frequency);
- per-agent actor loss -w^T Q1(o, (a_-i from the buffer, pi_i(o_i, w)), w), summed over agents through
  the shared trunk; all n agents' critic calls run as one batch of n*B rows.
MOMA-DDPG is the same update with one critic, policy_frequency 1 and no target noise (see moma_ddpg.py).
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import torch

from moma_ac.util.errors import MomaError
from moma_ac.core.networks import MultiHeadActor, VectorCritics
from moma_ac.deploy.omega import check_alpha


OBJECTIVE_NORMS = ("none", "reward-std")
UPDATE_PRECISIONS = ("float32", "bfloat16")
PARTNER_ACTIONS = ("buffer", "policy")
RELABEL_PRIORS = ("training", "uniform")


@dataclass(frozen=True, kw_only=True)
class TD3Config:
    """MOMA-TD3's hyperparameters, all in one place (moma-train's flags; config.json's "algo_config")."""

    learning_rate: float = 3e-4
    """Adam step size for actor and critics"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target smoothing coefficient"""
    batch_size: int = 256
    """minibatch size per update"""
    buffer_size: int = 1_000_000
    """replay capacity (transitions)"""
    hidden: tuple[int, ...] = (256, 256)
    """hidden widths of actor trunk and critics"""
    exploration_noise: float = 0.1
    """std of Gaussian action noise while collecting"""
    policy_noise: float = 0.2
    """std of target-policy smoothing noise"""
    noise_clip: float = 0.5
    """clip of the target-policy noise"""
    policy_frequency: int = 2
    """critic updates per actor (and target) update"""
    learning_starts: int = 25_000
    """uniform random actions before learning"""
    n_critics: int = 2
    """number of centralised critics (2 = clipped double-Q)"""
    preference_relabel: float = 0.0
    """fraction of each minibatch whose stored omega is replaced by a fresh one from the preference prior (0 = the paper)"""
    preference_alpha: tuple[int, ...] = ()
    """training preference prior Dirichlet(alpha), integers, one per objective, for episodes and relabelling (empty = uniform, the paper)"""
    preference_uniform: float = 0.0
    """fraction of the training omegas (episodes and relabelled rows) drawn uniform instead of from Dirichlet(alpha): trains the simplex's extremes"""
    relabel_prior: str = "training"
    """prior of the relabelled omegas: training (the episodes' prior, above) or uniform (the whole simplex's actor and critic learn from the episodes' data, wherever the episodes' prior puts them)"""
    objective_norm: str = "none"
    """critic loss per objective: none (the paper) or reward-std (each objective's squared TD error / batch reward variance)"""
    update_precision: str = "float32"
    """float32, or bfloat16: hidden-layer matmuls of the update under CPU autocast (AMX); output layers, losses, Adam in fp32"""
    actor_partner_actions: str = "buffer"
    """actor loss: the other agents' actions from the buffer (buffer, the paper) or their current pi(o, w) (policy)"""
    target_omegas: int = 1
    """policies the TD target may follow from the next state: 1 = the row's own pi'(., w) (the paper); K > 1 adds those of K-1 other rows' omegas and keeps the one best under w (the envelope target)"""

    def __post_init__(self):
        checks = {
            "learning_rate": self.learning_rate > 0, "gamma": 0 <= self.gamma <= 1, "tau": 0 < self.tau <= 1,
            "batch_size": self.batch_size >= 1, "buffer_size": self.buffer_size >= 1,
            "hidden": len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden),
            "exploration_noise": self.exploration_noise >= 0, "policy_noise": self.policy_noise >= 0,
            "noise_clip": self.noise_clip >= 0, "policy_frequency": self.policy_frequency >= 1,
            "learning_starts": self.learning_starts >= 0, "n_critics": self.n_critics in (1, 2),
            "preference_relabel": 0 <= self.preference_relabel <= 1,
            "objective_norm": self.objective_norm in OBJECTIVE_NORMS,
            "update_precision": self.update_precision in UPDATE_PRECISIONS,
            "actor_partner_actions": self.actor_partner_actions in PARTNER_ACTIONS,
            "relabel_prior": self.relabel_prior in RELABEL_PRIORS, "target_omegas": self.target_omegas >= 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise MomaError(f"invalid config values: {', '.join(f'{k}={getattr(self, k)!r}' for k in bad)}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def pick_target(q_next: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """q_next [C, B, d] -> [B, d]: per sample, the member whose scalarisation w.q is lowest (whole vector)."""
    if q_next.shape[0] == 1:
        return q_next[0]
    scal = (q_next * w.unsqueeze(0)).sum(-1)  # [C, B]
    idx = scal.argmin(0)  # ties -> the first critic
    return q_next.gather(0, idx.view(1, -1, 1).expand(1, *q_next.shape[1:]))[0]


def relabel_preferences(b: dict[str, torch.Tensor], fraction: float, generator,
                        alpha: tuple[int, ...] = (), uniform: float = 0.0) -> dict[str, torch.Tensor]:
    """Replace the omega of the first round(fraction * B) rows by fresh Dirichlet(alpha) samples (alpha empty: 1),
    each drawn uniform instead with probability `uniform` (preferences.sample_simplex's mixture).

    Valid off-policy: the critic learns Q(o, a, w) of pi(., w) for any w from any transition, since the
    stored reward is the vector, and the target uses pi'(o', w) for the new w. Rows are already a
    random sample, so taking the first ones is a random subset. Integer alpha: Gamma(a) is a sum of a Exp(1)
    draws, so the run's generator keeps it reproducible (torch's Gamma sampler takes no generator)."""
    k = round(fraction * b["w"].shape[0])
    if k == 0:
        return b
    d, device = b["w"].shape[1], b["w"].device

    def dirichlet(a: tuple[int, ...]) -> torch.Tensor:
        e = -torch.rand(k, sum(a), generator=generator, device=device).clamp_min(1e-12).log()  # Exp(1) draws
        g = torch.stack([part.sum(1) for part in e.split(list(a), dim=1)], dim=1)  # Gamma(a_j)
        return g / g.sum(1, keepdim=True)

    w = dirichlet(alpha or (1,) * d)
    if uniform > 0:
        flat = dirichlet((1,) * d)
        w = torch.where((torch.rand(k, 1, generator=generator, device=device) < uniform), flat, w)
    return {**b, "w": torch.cat([w, b["w"][k:]])}


def objective_weights(reward: torch.Tensor, norm: str) -> torch.Tensor | None:
    """[d] weights of each objective's squared TD error, mean 1, or None: 1 / the batch's reward variance,
    so an objective with small rewards (control cost near a slow gait) is fitted as closely as a large one."""
    if norm == "none":
        return None
    inv = 1.0 / reward.var(0).clamp_min(1e-4)
    return inv / inv.mean()


def joint_actions_per_agent(pi: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """[n, B, n, a]: row i is the buffer's joint action with agent i's part replaced by pi_i."""
    n = pi.shape[1]
    own = torch.eye(n, dtype=pi.dtype).view(n, 1, n, 1)
    return own * pi.unsqueeze(0) + (1 - own) * actions.unsqueeze(0)


@torch.no_grad()
def explore(actor, obs, w, noise_std: float, mask: torch.Tensor, generator) -> torch.Tensor:
    """obs [B, n, o], w [B, d] -> actor actions [B, n, a] plus Gaussian noise on real slots, in [-1, 1]."""
    a = actor(obs, w)
    if noise_std > 0:
        a = (a + torch.randn(a.shape, generator=generator, device=a.device) * noise_std * mask).clamp(-1, 1)
    return a


class MOMATD3:
    name = "moma-td3"

    def __init__(self, obs_dim: int, act_dims: tuple[int, ...], n_objectives: int, config: TD3Config,
                 generator: torch.Generator | None = None, device: torch.device | str = "cpu"):
        """generator: on `device` (the update's noise and relabelling draw from it)."""
        check_alpha(config.preference_alpha, n_objectives, config.preference_uniform)
        self.cfg, self.device = config, torch.device(device)
        self.n_agents, self.n_objectives = len(act_dims), n_objectives
        # initialised on the CPU (the same weights for a seed on every device), then moved
        self.actor = MultiHeadActor(obs_dim, act_dims, n_objectives, config.hidden).to(self.device)
        critic_in = self.n_agents * (obs_dim + self.actor.act_dim) + n_objectives
        self.critics = VectorCritics(critic_in, n_objectives, config.n_critics, config.hidden).to(self.device)
        self.actor_target, self.critics_target = copy.deepcopy(self.actor), copy.deepcopy(self.critics)
        for p in (*self.actor_target.parameters(), *self.critics_target.parameters()):
            p.requires_grad_(False)
        # fused: one kernel over all parameters instead of per-tensor ops (the same Adam)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.learning_rate, fused=True)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=config.learning_rate, fused=True)
        # padded action slots stay zero everywhere (noise included)
        mask = torch.zeros(self.n_agents, self.actor.act_dim)
        for i, a in enumerate(act_dims):
            mask[i, :a] = 1
        self.action_mask = mask.to(self.device)
        self.generator = generator
        self.n_updates = 0

    # --- the pieces of one update ---
    @torch.no_grad()
    def td_target(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """y = r + gamma (1 - term) Q_target*(o', pi'(o') + clipped noise) -> [B, d]."""
        if self.cfg.target_omegas > 1:
            next_value = self.envelope_next_value(b)
        else:
            q_next = self.critics_target(VectorCritics.inputs(b["next_obs"], self.target_actions(b["next_obs"], b["w"]), b["w"]))
            next_value = pick_target(q_next, b["w"])
        return b["reward"] + self.cfg.gamma * (1 - b["terminated"]).unsqueeze(1) * next_value

    def target_actions(self, next_obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """pi'(o', w) + clipped smoothing noise on the real action slots."""
        cfg, next_actions = self.cfg, self.actor_target(next_obs, w)
        if cfg.policy_noise > 0:
            noise = torch.randn(next_actions.shape, generator=self.generator, device=next_actions.device) * cfg.policy_noise
            next_actions = (next_actions + noise.clamp(-cfg.noise_clip, cfg.noise_clip) * self.action_mask).clamp(-1, 1)
        return next_actions

    def envelope_next_value(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """[B, d]: of the value vectors Q_target*(o', pi'(o', w_k), w_k) of K candidate omegas (the row's own w and
        K-1 other rows' omegas), the one whose utility w.Q is highest (each candidate's critics pessimistic under w).

        Why: with the row's own pi'(., w) alone, a part of the simplex whose policy fails (falls at once, say)
        bootstraps from that failure, so no action there looks better than failing: a fixed point. Following
        the best of the other omegas' policies from o' (generalised policy improvement, the envelope target of
        Yang et al. 2019) values o' at least as that policy does, and the actor at w learns to reach it."""
        B, K = b["w"].shape[0], self.cfg.target_omegas
        others = [torch.randperm(B, generator=self.generator, device=b["w"].device) for _ in range(K - 1)]
        cand = torch.cat([b["w"], *(b["w"][p] for p in others)])  # [K*B, d]
        next_obs = b["next_obs"].repeat(K, 1, 1)
        q_next = self.critics_target(VectorCritics.inputs(next_obs, self.target_actions(next_obs, cand), cand))
        w = b["w"].repeat(K, 1)
        v = pick_target(q_next, w).view(K, B, -1)  # [K, B, d]
        best = (v * b["w"].unsqueeze(0)).sum(-1).argmax(0)  # [B]; ties -> the row's own omega
        return v.gather(0, best.view(1, B, 1).expand(1, B, v.shape[-1]))[0]

    def critic_loss(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """Sum over critics and objectives of squared TD error, mean over the batch."""
        return self.critic_values_and_loss(b)[1]

    def critic_values_and_loss(self, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(Q [C, B, d], critic_loss): the values are what `update` reports as q_mean."""
        y = self.td_target(b)
        q = self.critics(VectorCritics.inputs(b["obs"], b["actions"], b["w"]))  # [C, B, d]
        sq = (q - y.unsqueeze(0)) ** 2
        weights = objective_weights(b["reward"], self.cfg.objective_norm)
        if weights is not None:
            sq = sq * weights
        return q, sq.sum(-1).mean(1).sum()

    def per_agent_actor_losses(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """[n]: -mean_B w.Q1(o, (a_-i from buffer, pi_i(o_i, w)), w); the n critic calls in one batch."""
        obs, w, n = b["obs"], b["w"], self.n_agents
        pi = self.actor(obs, w)
        joint = joint_actions_per_agent(pi, b["actions"])  # [n, B, n, a]
        B = obs.shape[0]
        x = VectorCritics.inputs(obs.repeat(n, 1, 1), joint.reshape(n * B, n, -1), w.repeat(n, 1))
        q1 = self.critics(x, members=1)[0]  # [n*B, d]
        return -(q1 * w.repeat(n, 1)).sum(-1).view(n, B).mean(1)

    def joint_actor_loss(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """-mean_B w.Q1(o, pi(o, w), w): every agent's action from the current policy at the row's omega.

        Its gradient for head i is that of agent i's term with the partners' current actions held fixed, so
        it equals the per-agent sum with buffer actions replaced by pi (tested), in one critic call of B rows.
        Why: a relabelled row's buffer actions were chosen for another omega, and a partner's old action is
        not what it does now; each head then answers the team it is actually deployed with."""
        obs, w = b["obs"], b["w"]
        q1 = self.critics(VectorCritics.inputs(obs, self.actor(obs, w), w), members=1)[0]  # [B, d]
        return -(q1 * w).sum(-1).mean()

    def actor_loss(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        """Summed over agents: every head's term and the shared trunk get one gradient step."""
        if self.cfg.actor_partner_actions == "policy":
            return self.joint_actor_loss(b)
        return self.per_agent_actor_losses(b).sum()

    @torch.no_grad()
    def soft_update(self) -> None:
        tau = self.cfg.tau
        for net, tgt in ((self.actor, self.actor_target), (self.critics, self.critics_target)):
            torch._foreach_lerp_(list(tgt.parameters()), list(net.parameters()), tau)

    def precision(self):
        """Context of the update's forward passes: bf16 autocast when configured (backward follows it)."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.update_precision == "bfloat16")

    def update(self, b: dict[str, torch.Tensor]) -> dict:
        """One TD3 update. Returns critic_loss (and actor_loss on delayed steps) as floats, and q_mean: Q1's
        mean per objective over the batch, a [d] tensor left on its device (read only when logged)."""
        if self.cfg.preference_relabel > 0:
            prior = (self.cfg.preference_alpha, self.cfg.preference_uniform) if self.cfg.relabel_prior == "training" else ((), 0.0)
            b = relabel_preferences(b, self.cfg.preference_relabel, self.generator, *prior)
        self.critic_opt.zero_grad(set_to_none=True)
        with self.precision():
            q, loss_c = self.critic_values_and_loss(b)
        loss_c.backward()
        self.critic_opt.step()
        self.n_updates += 1
        out = {"critic_loss": loss_c.item(), "q_mean": q[0].detach().float().mean(0)}
        if self.n_updates % self.cfg.policy_frequency == 0:
            params = list(self.actor.parameters())
            with self.precision():
                loss_a = self.actor_loss(b)
            # grads for the actor only: the critic's weight grads are never computed
            for p, g in zip(params, torch.autograd.grad(loss_a, params)):
                p.grad = g
            self.actor_opt.step()
            self.soft_update()
            out["actor_loss"] = loss_a.item()
        return out

    # --- acting ---
    def act(self, obs, w, noise_std: float = 0.0) -> torch.Tensor:
        return explore(self.actor, obs, w, noise_std, self.action_mask, self.generator)

    # --- checkpointing (tensors only; safetensors on disk) ---
    def modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critics": self.critics,
                "actor_target": self.actor_target, "critics_target": self.critics_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor_opt": self.actor_opt, "critic_opt": self.critic_opt}
