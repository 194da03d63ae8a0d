"""Replay buffer in preallocated arrays (no per-transition Python objects)."""
from __future__ import annotations

import numpy as np
import torch


class ReplayBuffer:
    FIELDS = ("obs", "actions", "reward", "next_obs", "terminated", "w")

    def __init__(self, capacity: int, n_agents: int, obs_dim: int, act_dim: int, n_objectives: int):
        self.capacity, self.size, self.pos = int(capacity), 0, 0
        f32 = np.float32
        self.obs = np.zeros((capacity, n_agents, obs_dim), f32)
        self.actions = np.zeros((capacity, n_agents, act_dim), f32)
        self.reward = np.zeros((capacity, n_objectives), f32)
        self.next_obs = np.zeros((capacity, n_agents, obs_dim), f32)
        self.terminated = np.zeros((capacity,), f32)
        self.w = np.zeros((capacity, n_objectives), f32)

    def add(self, obs, actions, reward, next_obs, terminated: bool, w) -> None:
        p = self.pos
        self.obs[p], self.actions[p], self.reward[p] = obs, actions, reward
        self.next_obs[p], self.terminated[p], self.w[p] = next_obs, float(terminated), w
        self.pos = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size, size=batch_size)
        return {k: torch.from_numpy(getattr(self, k)[idx]) for k in self.FIELDS}

    # --- checkpointing: plain arrays, never pickle ---
    def state_dict(self) -> dict[str, np.ndarray]:
        n = self.size
        out = {k: getattr(self, k)[:n] for k in self.FIELDS}
        out["meta"] = np.array([self.size, self.pos], dtype=np.int64)
        return out

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.size, self.pos = (int(v) for v in state["meta"])
        for k in self.FIELDS:
            getattr(self, k)[: self.size] = state[k]
