"""Algorithm registry: name -> (class, config class)."""
from __future__ import annotations

import dataclasses

from ..errors import MomaError
from .moma_ddpg import DDPGConfig, MOMADDPG
from .moma_td3 import MOMATD3, TD3Config

ALGOS = {"moma-td3": (MOMATD3, TD3Config), "moma-ddpg": (MOMADDPG, DDPGConfig)}


def check_algo(name: str):
    if name not in ALGOS:
        raise MomaError(f"unknown algorithm {name!r}; valid: {', '.join(ALGOS)}")
    return ALGOS[name]


def make_config(name: str, **overrides):
    _, config_cls = check_algo(name)
    fields = {f.name for f in dataclasses.fields(config_cls)}
    unknown = set(overrides) - fields
    if unknown:
        raise MomaError(f"unknown {name} hyperparameters: {', '.join(sorted(unknown))}")
    return config_cls(**overrides)


def make_algo(name: str, spec, config=None, generator=None):
    algo_cls, _ = check_algo(name)
    config = config if config is not None else make_config(name)
    return algo_cls(spec.obs_dim, spec.act_dims, spec.n_objectives, config, generator=generator)
