"""Algorithm registry: name -> (class, config class)."""
from __future__ import annotations

import dataclasses

from moma_ac.util.errors import MomaError
from moma_ac.core.algos.ind_td3 import INDMOTD3
from moma_ac.core.algos.moma_ddpg import DDPGConfig, MOMADDPG
from moma_ac.core.algos.moma_td3 import MOMATD3, TD3Config

# outer-td3 (a grid of fixed-omega MA-TD3s) is a training procedure over moma-td3: see moma_ac.studies.outer_loop
ALGOS = {"moma-td3": (MOMATD3, TD3Config), "moma-ddpg": (MOMADDPG, DDPGConfig), "ind-td3": (INDMOTD3, TD3Config)}
OUTER_LOOP = "outer-td3"


def check_algo(name: str):
    if name == OUTER_LOOP:
        return ALGOS["moma-td3"]
    if name not in ALGOS:
        raise MomaError(f"unknown algorithm {name!r}; valid: {', '.join([*ALGOS, OUTER_LOOP])}")
    return ALGOS[name]


def make_config(name: str, **overrides):
    """The hyperparameters of algorithm `name` (TD3Config or DDPGConfig) with `overrides`; MomaError names an
    unknown algorithm or field."""
    _, config_cls = check_algo(name)
    fields = {f.name for f in dataclasses.fields(config_cls)}
    unknown = set(overrides) - fields
    if unknown:
        raise MomaError(f"unknown {name} hyperparameters: {', '.join(sorted(unknown))}")
    return config_cls(**overrides)


def config_from_record(name: str, recorded: dict):
    """The config a run's config.json records (`algo_config`): JSON lists back to tuples; a field added since the
    run was written counts at its default."""
    return make_config(name, **{k: tuple(v) if isinstance(v, list) else v for k, v in recorded.items()})


def make_algo(name: str, spec, config=None, generator=None, device="cpu"):
    algo_cls, _ = check_algo(name)
    config = config if config is not None else make_config(name)
    return algo_cls(spec.obs_dim, spec.act_dims, spec.n_objectives, config, generator=generator, device=device)
