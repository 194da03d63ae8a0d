"""MOMA-DDPG: the MOMA-TD3 update with one centralised vector critic, policy_frequency 1, no target noise."""
from __future__ import annotations

from dataclasses import dataclass

from moma_ac.core.algos.moma_td3 import MOMATD3, TD3Config


@dataclass(frozen=True, kw_only=True)
class DDPGConfig(TD3Config):
    """MOMA-DDPG: TD3Config without target smoothing, with one critic and an actor update every step."""

    policy_noise: float = 0.0
    """no target-policy smoothing in DDPG"""
    policy_frequency: int = 1
    """actor and targets updated every step"""
    n_critics: int = 1
    """a single critic"""


class MOMADDPG(MOMATD3):
    name = "moma-ddpg"
