"""Replay buffer in preallocated arrays (no per-transition Python objects).

The numpy arrays are the buffer (what checkpoints hold). On a device other than the CPU it keeps a copy
there too, one packed row per transition (one host-to-device copy per step), and samples from that copy:
the same rows as the numpy path for the same generator, gathered on the device."""
from __future__ import annotations

import numpy as np
import torch


class ReplayBuffer:
    FIELDS = ("obs", "actions", "reward", "next_obs", "terminated", "w")

    def __init__(self, capacity: int, n_agents: int, obs_dim: int, act_dim: int, n_objectives: int,
                 device: torch.device | str | None = None, device_copy: bool | None = None):
        """device: where `sample` puts its batch. device_copy: keep and sample the copy on `device` (default:
        when it is not the CPU; True on the CPU runs that code path where there is no GPU, as tests do)."""
        self.capacity, self.size, self.pos = int(capacity), 0, 0
        f32 = np.float32
        self.obs = np.zeros((capacity, n_agents, obs_dim), f32)
        self.actions = np.zeros((capacity, n_agents, act_dim), f32)
        self.reward = np.zeros((capacity, n_objectives), f32)
        self.next_obs = np.zeros((capacity, n_agents, obs_dim), f32)
        self.terminated = np.zeros((capacity,), f32)
        self.w = np.zeros((capacity, n_objectives), f32)
        self.device = torch.device(device or "cpu")
        use_copy = self.device.type != "cpu" if device_copy is None else device_copy
        self.on_device = DeviceCopy(self, self.device) if use_copy else None

    def add(self, obs, actions, reward, next_obs, terminated: bool, w) -> None:
        p = self.pos
        self.obs[p], self.actions[p], self.reward[p] = obs, actions, reward
        self.next_obs[p], self.terminated[p], self.w[p] = next_obs, float(terminated), w
        if self.on_device is not None:
            self.on_device.write(p, p + 1)
        self.pos = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        idx = rng.integers(0, self.size, size=batch_size)
        if self.on_device is not None:
            return self.on_device.gather(idx)
        return {k: torch.from_numpy(getattr(self, k)[idx]) for k in self.FIELDS}

    # --- checkpointing: plain arrays, never pickle ---
    def state_dict(self) -> dict[str, np.ndarray]:
        n = self.size
        out = {k: getattr(self, k)[:n] for k in self.FIELDS}
        out["meta"] = np.array([self.size, self.pos], dtype=np.int64)
        return out

    PLAUSIBLE = 1e8  # |observation|, |reward| beyond this is damage, not physics (a sim that blows up stops far below)

    @classmethod
    def implausible(cls, state: dict[str, np.ndarray]) -> list[str]:
        """The fields of a state_dict whose rows cannot be transitions: not finite, |obs| or |reward| beyond
        PLAUSIBLE, actions outside [-1, 1], terminated not 0/1, omegas off the simplex. [] when all can be."""
        bad = []
        for k in cls.FIELDS:
            v = state[k]
            if not np.isfinite(v).all():
                bad.append(f"{k} (not finite)")
            elif k in ("obs", "next_obs", "reward") and v.size and np.abs(v).max() > cls.PLAUSIBLE:
                bad.append(f"{k} (|x| > {cls.PLAUSIBLE:g})")
            elif k == "actions" and v.size and np.abs(v).max() > 1:
                bad.append(f"{k} (outside [-1, 1])")
            elif k == "terminated" and not np.isin(v, (0.0, 1.0)).all():
                bad.append(f"{k} (not 0 or 1)")
            elif k == "w" and v.size and (v.min() < 0 or np.abs(v.sum(axis=-1) - 1).max() > 1e-4):
                bad.append(f"{k} (off the simplex)")
        return bad

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        size, pos = (int(v) for v in state["meta"])
        if size > self.capacity:
            raise ValueError(f"a buffer of {size} rows does not fit this one's {self.capacity}")
        order = slice(None)
        if size < self.capacity and pos != size:  # it wrapped at a smaller capacity (a resume with more --steps)
            order, pos = np.r_[pos:size, 0:pos], size  # oldest first, the next row after the newest
        self.size, self.pos = size, pos
        for k in self.FIELDS:
            getattr(self, k)[: self.size] = state[k][order]
        if self.on_device is not None:
            self.on_device.write(0, self.size)


class DeviceCopy:
    """The buffer's rows on a device, packed [capacity, width] (the fields side by side, float32)."""

    def __init__(self, buffer: ReplayBuffer, device: torch.device):
        self.buffer, self.device = buffer, device
        self.widths = [int(np.prod(getattr(buffer, k).shape[1:])) for k in buffer.FIELDS]
        self.rows = torch.zeros(buffer.capacity, sum(self.widths), device=device)

    def write(self, start: int, stop: int) -> None:
        b = self.buffer
        packed = np.concatenate([getattr(b, k)[start:stop].reshape(stop - start, -1) for k in b.FIELDS], axis=1)
        self.rows[start:stop].copy_(torch.from_numpy(packed), non_blocking=False)

    def gather(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        rows = self.rows[torch.from_numpy(idx).to(self.device)]
        out = {}
        for k, part in zip(self.buffer.FIELDS, rows.split(self.widths, dim=1)):
            out[k] = part.reshape(len(idx), *getattr(self.buffer, k).shape[1:])
        return out
