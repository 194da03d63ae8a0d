"""Any MOMAland / PettingZoo parallel env with Box observations and actions and vector rewards, as a testbed
env: `moma-train --task momaland:catch_v0` (MOMAland's registry name) or `--task package.module:factory`
(a callable returning the ParallelEnv). The training loop and the evaluation see the same array API as
core.testbed.MomaEnv (spec, reset_arrays, step_arrays).

What is chosen for an env that is not a MaMuJoCo robot:
- the team reward is the mean over agents of each agent's reward vector (MOMA-AC's critic is centralised
  over one team return; MaMuJoCo gives every agent the same vector, so there it is that vector);
- actions are the actor's [-1, 1] rescaled to each agent's Box; observations are zero-padded to the largest
  and clipped to their Box;
- an episode ends when any agent terminates or truncates, or after `max_episode_steps`;
- observation entries are named obs_<k> (field "value") in the task spec and in bundles.
"""
from __future__ import annotations

import functools
import importlib
import warnings
from dataclasses import dataclass

import numpy as np

from moma_ac.deploy.taskspec import AgentSpec, TaskSpec
from moma_ac.util.errors import MomaError

MOMALAND = "momaland"


def is_external(task_id: str) -> bool:
    """Task ids with a ':' name an env by entry point; the others are core.testbed.TASKS."""
    return ":" in task_id


def parallel_env(task_id: str, **kwargs):
    """The ParallelEnv a task id names: `momaland:<name>` from MOMAland's registry, else `module:factory`."""
    prefix, _, name = task_id.partition(":")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # MOMAland and pettingzoo warn at import about their own deprecations
            if prefix == MOMALAND:
                from momaland.utils.all_modules import all_environments
                if name not in all_environments:
                    raise MomaError(f"unknown MOMAland env {name!r}; valid: {', '.join(sorted(all_environments))}")
                factory = getattr(all_environments[name], "parallel_env", None)
                if factory is None:
                    raise MomaError(f"MOMAland env {name!r} has no parallel version (AEC only)")
            else:
                factory = getattr(importlib.import_module(prefix), name, None)
                if not callable(factory):
                    raise MomaError(f"{task_id!r}: module {prefix!r} has no callable {name!r}")
            return factory(**kwargs)
    except ImportError as e:
        raise MomaError(f"{task_id!r}: cannot import it ({e})") from None


@dataclass(frozen=True)
class ExternalTaskDef:
    """What check_task_id returns for an external env (objectives only: the rest comes from the env)."""

    objectives: tuple[str, ...]


@functools.lru_cache(maxsize=None)
def task_def(task_id: str) -> ExternalTaskDef:
    env = ExternalEnv(task_id)
    env.close()
    return ExternalTaskDef(env.spec.objectives)


def _box(space, what: str, task_id: str, agent: str):
    import gymnasium
    if not isinstance(space, gymnasium.spaces.Box) or len(space.shape) != 1:
        raise MomaError(f"{task_id!r}: {agent}'s {what} space is {space}, MOMA-AC needs a 1-d Box")
    return space


class ExternalEnv:
    """A ParallelEnv behind MomaEnv's array API (see the module docstring for what is chosen)."""

    def __init__(self, task_id: str, seed: int | None = None, max_episode_steps: int = 1000, **_ignored):
        self.task_id, self._seed = task_id, seed
        self.env = parallel_env(task_id)
        self.possible_agents = list(self.env.possible_agents)
        self.agents = list(self.possible_agents)
        obs_spaces = [_box(self.env.observation_space(a), "observation", task_id, a) for a in self.possible_agents]
        act_spaces = [_box(self.env.action_space(a), "action", task_id, a) for a in self.possible_agents]
        if not hasattr(self.env, "reward_space"):
            raise MomaError(f"{task_id!r} has no reward_space: MOMA-AC needs MOMAland's vector rewards")
        d = int(self.env.reward_space(self.possible_agents[0]).shape[0])
        agents = tuple(AgentSpec(str(a), tuple(f"action_{k}" for k in range(act.shape[0])),
                                 tuple((f"obs_{k}", "value") for k in range(obs.shape[0])),
                                 tuple((float(lo), float(hi)) for lo, hi in zip(obs.low, obs.high)))
                       for a, obs, act in zip(self.possible_agents, obs_spaces, act_spaces))
        obs_dim, act_dim = max(a.obs_dim for a in agents), max(a.act_dim for a in agents)
        names = getattr(self.env, "metadata", {}).get("reward_names") or tuple(f"objective_{k}" for k in range(d))
        self.spec = TaskSpec(task_id, tuple(names), agents, obs_dim, act_dim, 1.0, max_episode_steps)
        self._act_low = [act.low.astype(np.float64) for act in act_spaces]
        self._act_span = [(act.high - act.low).astype(np.float64) for act in act_spaces]
        self._obs = np.zeros((len(agents), obs_dim))
        self._low = np.full((len(agents), obs_dim), -np.inf)
        self._high = np.full((len(agents), obs_dim), np.inf)
        for i, obs in enumerate(obs_spaces):
            self._low[i, : obs.shape[0]], self._high[i, : obs.shape[0]] = obs.low, obs.high
        self._was_reset = False
        self.episode_steps = 0

    @property
    def num_agents(self) -> int:
        return len(self.possible_agents)

    def _store(self, obs: dict) -> np.ndarray:
        for i, a in enumerate(self.possible_agents):
            if a in obs:  # an agent that left keeps its last observation (the episode ends with it)
                o = np.asarray(obs[a], dtype=np.float64).reshape(-1)
                self._obs[i, : o.shape[0]] = o
        return np.clip(self._obs, self._low, self._high)

    def observations(self) -> np.ndarray:
        return np.clip(self._obs, self._low, self._high)

    def reset_arrays(self, seed: int | None = None) -> np.ndarray:
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None
        obs, _ = self.env.reset(seed=seed)
        self._obs[:] = 0.0
        self.agents, self.episode_steps, self._was_reset = list(self.possible_agents), 0, True
        return self._store(obs)

    def step_arrays(self, actions: np.ndarray):
        """actions [n_agents, >= act_dim] in [-1, 1] (clipped) -> obs, team reward [d], terminated, truncated."""
        if not self._was_reset:
            raise MomaError("step_arrays() before the first reset_arrays()")
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        act = {a: (self._act_low[i] + (actions[i, : len(self._act_low[i])] + 1.0) / 2.0 * self._act_span[i])
               .astype(np.float32) for i, a in enumerate(self.possible_agents) if a in self.env.agents}
        obs, rewards, terms, truncs, _ = self.env.step(act)
        reward = np.mean([np.asarray(rewards[a], dtype=np.float64) for a in rewards], axis=0)
        self.episode_steps += 1
        terminated = any(bool(terms.get(a, False)) for a in self.possible_agents)
        truncated = (any(bool(truncs.get(a, False)) for a in self.possible_agents)
                     or self.episode_steps >= self.spec.max_episode_steps or not self.env.agents)
        if terminated or truncated:
            self.agents = []
        return self._store(obs), reward, terminated, truncated and not terminated

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()
