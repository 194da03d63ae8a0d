"""MOMA-AC: preference-conditioned multi-objective multi-agent actor-critic (MOMA-TD3, MOMA-DDPG).

The public API (everything else is reachable by its module, but may move):

    import moma_ac
    team = moma_ac.load_team("bundles/HalfCheetah-2x3")      # one decentralised policy per agent
    env = moma_ac.make_env("HalfCheetah-2x3")                # PettingZoo-parallel, vector rewards
    obs, _ = env.reset(seed=0)
    actions = {name: agent(obs[name], [0.8, 0.2]) for name, agent in zip(env.agents, team)}
    obs, rewards, terminated, truncated, _ = env.step(actions)

Training: `moma_ac.Trainer(moma_ac.RunConfig(task="HalfCheetah-2x3", steps=..., out=...), moma_ac.TD3Config())`.

Layout, by who uses each part (imports run one way, cli -> studies -> core -> deploy -> util):
- `moma_ac.deploy`: what a robot needs (task spec, omega rules, bundles, ONNX agent): numpy + safetensors only;
- `moma_ac.core`: the paper (testbed, networks, buffer, algos, training, checkpoints, evaluation, metrics);
- `moma_ac.studies`: sweeps, baselines, distillation, reports and statistics; `moma_ac.cli`: the moma-* commands;
- `moma_ac.util`: errors, atomic writes, the run lock.

Names are imported on first use, so `import moma_ac` (and `moma_ac.deploy`) stays torch-free on agent hosts.
Pure Python/torch: nothing in this package imports ROS.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> (module, attribute)
_API = {
    "load_team": ("moma_ac.deploy.bundle", "load_team"),
    "load_agent": ("moma_ac.deploy.bundle", "load_agent"),
    "AgentPolicy": ("moma_ac.deploy.bundle", "AgentPolicy"),
    "TaskSpec": ("moma_ac.deploy.taskspec", "TaskSpec"),
    "AgentSpec": ("moma_ac.deploy.taskspec", "AgentSpec"),
    "make_env": ("moma_ac.core.testbed", "make"),
    "task_spec": ("moma_ac.core.testbed", "task_spec"),
    "TASKS": ("moma_ac.core.testbed", "TASKS"),
    "Trainer": ("moma_ac.core.training", "Trainer"),
    "RunConfig": ("moma_ac.core.training", "RunConfig"),
    "TD3Config": ("moma_ac.core.algos", "TD3Config"),
    "make_config": ("moma_ac.core.algos", "make_config"),
    "METRIC_NAMES": ("moma_ac.core.metrics", "NAMES"),
    "summary_line": ("moma_ac.core.metrics", "summary_line"),
    "DDPGConfig": ("moma_ac.core.algos", "DDPGConfig"),
    "evaluate": ("moma_ac.core.evaluation", "evaluate"),
    "MomaError": ("moma_ac.util.errors", "MomaError"),
}
__all__ = sorted(_API) + ["__version__"]

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time each name is imported on first use
    from moma_ac.core.algos import DDPGConfig, TD3Config, make_config
    from moma_ac.core.metrics import NAMES as METRIC_NAMES
    from moma_ac.core.metrics import summary_line
    from moma_ac.core.evaluation import evaluate
    from moma_ac.core.testbed import TASKS, task_spec
    from moma_ac.core.testbed import make as make_env
    from moma_ac.core.training import RunConfig, Trainer
    from moma_ac.deploy.bundle import AgentPolicy, load_agent, load_team
    from moma_ac.deploy.taskspec import AgentSpec, TaskSpec
    from moma_ac.util.errors import MomaError


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'moma_ac' has no attribute {name!r}")
    module, attr = _API[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
