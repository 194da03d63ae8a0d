"""MOMA-MuJoCo testbed: MaMuJoCo factorisations around MO-Gymnasium v5 vector-reward envs.

`make(task_id, seed=...)` returns a `MomaEnv`, a PettingZoo parallel env with MOMAland's
`reward_space(agent)`. Local observations are MaMuJoCo's (agent_obsk=1) zero-padded to the
largest agent observation; every agent gets its own copy of the team reward vector.

Besides the dict API, `MomaEnv` has an array API (`reset_arrays`, `step_arrays`) used by the
trainer, the evaluator and the ROS sim node: observations `[n_agents, obs_dim]`, actions
`[n_agents, act_dim]` (padded), reward `[n_objectives]`.

Why we gather observations ourselves: MaMuJoCo's `build_obs` walks Python lists every step.
For the categories these robots use (qpos, qvel) a local observation is a fixed gather from
`concat(qpos, qvel)`; we derive the gather indices from MaMuJoCo itself (index-encoded data, as
its own `create_observation_mapping` does) and test that it equals MaMuJoCo's output.
"""
from __future__ import annotations

import contextlib
import io
import sys
import warnings
from dataclasses import dataclass

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from moma_ac.core import external_env
from moma_ac.deploy.taskspec import AgentSpec, TaskSpec
from moma_ac.util.errors import MomaError


@dataclass(frozen=True)
class TaskDef:
    scenario: str
    agent_conf: str
    mo_env_id: str
    objectives: tuple[str, ...]


TASKS: dict[str, TaskDef] = {
    "HalfCheetah-1x6": TaskDef("HalfCheetah", "1x6", "mo-halfcheetah-v5", ("forward_velocity", "control_cost")),
    "HalfCheetah-2x3": TaskDef("HalfCheetah", "2x3", "mo-halfcheetah-v5", ("forward_velocity", "control_cost")),
    "HalfCheetah-6x1": TaskDef("HalfCheetah", "6x1", "mo-halfcheetah-v5", ("forward_velocity", "control_cost")),
    "Hopper-1x3": TaskDef("Hopper", "1x3", "mo-hopper-2obj-v5", ("forward_velocity", "jump_height")),
    "Hopper-3x1": TaskDef("Hopper", "3x1", "mo-hopper-2obj-v5", ("forward_velocity", "jump_height")),
    "Hopper-3x1-3obj": TaskDef("Hopper", "3x1", "mo-hopper-v5", ("forward_velocity", "jump_height", "control_cost")),
    "Walker2d-1x6": TaskDef("Walker2d", "1x6", "mo-walker2d-v5", ("forward_velocity", "control_cost")),
    "Walker2d-2x3": TaskDef("Walker2d", "2x3", "mo-walker2d-v5", ("forward_velocity", "control_cost")),
}


def check_task_id(task_id: str) -> TaskDef:
    """The definition of a task id: one of TASKS, or an external env named by entry point (`momaland:<name>`,
    `module:factory`: core.external_env), whose objectives come from the env itself."""
    if external_env.is_external(task_id):
        return external_env.task_def(task_id)
    if task_id not in TASKS:
        raise MomaError(f"unknown task id {task_id!r}; valid: {', '.join(TASKS)}, or momaland:<name> / "
                        "module:factory for a MOMAland or PettingZoo parallel env")
    return TASKS[task_id]


_QUIET_MUJOCO = ("settotalmass",)  # a deprecation in gymnasium's HalfCheetah XML, printed per env build


def _mujoco_warning(msg: str) -> None:
    if not any(q in msg for q in _QUIET_MUJOCO):
        print(f"MuJoCo warning: {msg}", file=sys.stderr)


def _import_backends():
    """Import MO-Gymnasium and MaMuJoCo without their import-time notices (an Adroit notice that does
    not concern these tasks) and with MuJoCo's per-build XML deprecation warning filtered."""
    import mujoco

    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics  # noqa: F401
        import mo_gymnasium
    mujoco.set_mju_user_warning(_mujoco_warning)
    return mo_gymnasium


def _mamujoco(task: TaskDef, gym_env):
    from gymnasium_robotics import mamujoco_v1
    from gymnasium_robotics.envs.multiagent_mujoco.obsk import get_parts_and_edges

    if task.agent_conf.startswith("1x"):
        # One agent driving every joint. MaMuJoCo's agent_conf=None would make it fully observable
        # with the gym observation; we keep the obsk=1 graph so all decompositions share one code path.
        parts, edges, globals_ = get_parts_and_edges(task.scenario, None)
        factorization = {"partition": parts, "edges": edges, "globals": globals_}
        return mamujoco_v1.parallel_env(task.scenario, task.agent_conf, agent_obsk=1,
                                        agent_factorization=factorization, gym_env=gym_env)
    return mamujoco_v1.parallel_env(task.scenario, task.agent_conf, agent_obsk=1, gym_env=gym_env)


class _ProbeData:
    """Stand-in MuJoCo data with chosen values in concat(qpos, qvel) order, fed to MaMuJoCo's build_obs."""

    def __init__(self, values: np.ndarray, nq: int):
        self.qpos, self.qvel = values[:nq], values[nq:]


_ENCODE = 1e-3  # index k is encoded as (k + 1) * 1e-3: small enough to pass MaMuJoCo's +-10 clips


def _probe_agent_obs(mamujoco, agent_id: int, nq: int, nv: int):
    """Gather indices into concat(qpos, qvel) and per-entry clip bounds of one agent's observation."""
    n = nq + nv
    coded = mamujoco._get_obs_agent(agent_id, _ProbeData((np.arange(n) + 1) * _ENCODE, nq))
    idx = np.rint(np.asarray(coded) / _ENCODE).astype(np.int64) - 1
    high = np.asarray(mamujoco._get_obs_agent(agent_id, _ProbeData(np.full(n, 1e9), nq)), dtype=np.float64)
    low = np.asarray(mamujoco._get_obs_agent(agent_id, _ProbeData(np.full(n, -1e9), nq)), dtype=np.float64)
    high[high >= 1e9], low[low <= -1e9] = np.inf, -np.inf
    return idx, low, high


class MomaEnv(ParallelEnv):
    """MOMAland-style multi-objective PettingZoo ParallelEnv over MaMuJoCo + MO-Gymnasium (see module
    docstring): dict observations and actions per agent, a vector reward per agent (`reward_space`, each agent
    gets the team's reward vector), `unwrapped`, `state()`. Passes pettingzoo's parallel_api_test and
    MOMAland's API test (tests/core/test_testbed_api.py). The array API (reset_arrays/step_arrays) is the
    training loop's fast path over the same env."""

    metadata = {"name": "moma_mujoco", "is_parallelizable": True, "render_modes": ["rgb_array"]}

    def __init__(self, task_id: str, seed: int | None = None, max_episode_steps: int = 1000,
                 render_mode: str | None = None):
        task = check_task_id(task_id)
        mo_gymnasium = _import_backends()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_env = mo_gymnasium.make(task.mo_env_id, max_episode_steps=max_episode_steps,
                                        render_mode=render_mode)
            self.mamujoco = _mamujoco(task, gym_env)
        self.gym_env = gym_env
        # step_arrays steps the MO-Gymnasium env itself and keeps the time limit (spec.max_episode_steps)
        # here: its TimeLimit and OrderEnforcing wrappers cost about a fifth of an env step in Python
        self._core = gym_env.unwrapped
        import mujoco
        self._kinematics = mujoco.mj_kinematics
        self._was_reset = False
        self.task_id = task_id
        self._seed = seed
        model = gym_env.unwrapped.model
        self._data = gym_env.unwrapped.data
        nq, nv = model.nq, model.nv
        qpos_joint = {int(model.jnt_qposadr[j]): model.joint(j).name for j in range(model.njnt)}
        self._qpos_adr = {n: a for a, n in qpos_joint.items()}
        self._dof_adr = {model.joint(j).name: int(model.jnt_dofadr[j]) for j in range(model.njnt)}
        dof_joint = {int(model.jnt_dofadr[j]): model.joint(j).name for j in range(model.njnt)}

        agents, gathers, act_index = [], [], []
        for i, part in enumerate(self.mamujoco.agent_action_partitions):
            idx, low, high = _probe_agent_obs(self.mamujoco, i, nq, nv)
            obs = tuple((qpos_joint[k], "position") if k < nq else (dof_joint[k - nq], "velocity") for k in idx)
            acts = tuple(model.joint(int(model.actuator_trnid[n.act_ids, 0])).name for n in part)
            agents.append(AgentSpec(f"agent_{i}", acts, obs, tuple(zip(low.tolist(), high.tolist()))))
            gathers.append(idx)
            act_index.append(np.array([n.act_ids for n in part], dtype=np.int64))
        obs_dim = max(a.obs_dim for a in agents)
        act_dim = max(a.act_dim for a in agents)
        self.spec = TaskSpec(task_id, task.objectives, tuple(agents), obs_dim, act_dim,
                             float(gym_env.unwrapped.dt), max_episode_steps)
        # One flat gather for all agents: padded slots point at an extra zero element.
        state_len = nq + nv
        self._gather = np.full((len(agents), obs_dim), state_len, dtype=np.int64)
        self._low = np.full((len(agents), obs_dim), -np.inf)
        self._high = np.full((len(agents), obs_dim), np.inf)
        for i, (idx, agent) in enumerate(zip(gathers, agents)):
            self._gather[i, : len(idx)] = idx
            self._low[i, : len(idx)], self._high[i, : len(idx)] = np.array(agent.clip).T
        self._state = np.zeros(state_len + 1)
        self._act_index = act_index
        self._global_action = np.zeros(gym_env.action_space.shape, dtype=np.float64)
        self.possible_agents = [a.name for a in agents]
        self.agents = list(self.possible_agents)
        d = len(task.objectives)
        self._obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self._act_spaces = {a.name: gymnasium.spaces.Box(-1.0, 1.0, (a.act_dim,), np.float32) for a in agents}
        self._reward_space = gymnasium.spaces.Box(-np.inf, np.inf, (d,), np.float32)
        # MOMAland's and PettingZoo's attribute forms of the same spaces
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = dict(self._act_spaces)
        self.reward_spaces = {a: self._reward_space for a in self.possible_agents}
        self.render_mode = render_mode
        self.episode_steps = 0

    # --- spaces (PettingZoo / MOMAland) ---
    def observation_space(self, agent: str):
        return self._obs_space

    def action_space(self, agent: str):
        return self._act_spaces[agent]

    def reward_space(self, agent: str):
        return self._reward_space

    @property
    def num_agents(self) -> int:
        return len(self.possible_agents)

    def state(self) -> np.ndarray:
        """The global state a centralised critic may see: MuJoCo's qpos and qvel."""
        return np.concatenate([self._data.qpos, self._data.qvel])

    # --- array API ---
    def observations(self) -> np.ndarray:
        """[n_agents, obs_dim] local observations of the current state, zero-padded."""
        n = len(self._state) - 1
        nq = self._data.qpos.shape[0]
        self._state[:nq] = self._data.qpos
        self._state[nq:n] = self._data.qvel
        return np.clip(self._state[self._gather], self._low, self._high)

    def reset_arrays(self, seed: int | None = None) -> np.ndarray:
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None  # seed once, like gymnasium
        self.gym_env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self.episode_steps = 0
        self._was_reset = True
        return self.observations()

    def step_arrays(self, actions: np.ndarray):
        """actions [n_agents, >= act_dim] in [-1, 1] (clipped). Returns obs, reward[d], terminated, truncated."""
        if not self._was_reset:
            raise MomaError("step_arrays() before the first reset_arrays()")  # gymnasium's OrderEnforcing rule
        actions = np.asarray(actions, dtype=np.float64)
        for i, idx in enumerate(self._act_index):
            self._global_action[idx] = actions[i, : len(idx)]
        np.clip(self._global_action, -1.0, 1.0, out=self._global_action)
        _, reward, terminated, _, _ = self._core.step(self._global_action)
        # mj_step leaves MuJoCo's poses (xpos, xanchor, geom_xpos) at its last substep's start: bring them to the
        # state returned, which the sim's TF, markers and the URDF's kinematics describe (1.5 us; dynamics unchanged)
        self._kinematics(self._core.model, self._data)
        self.episode_steps += 1
        truncated = self.episode_steps >= self.spec.max_episode_steps  # gymnasium's TimeLimit rule
        if terminated or truncated:
            self.agents = []
        return self.observations(), np.array(reward, dtype=np.float64), bool(terminated), bool(truncated)

    def joint_addresses(self) -> tuple[dict[str, int], dict[str, int]]:
        """qpos and qvel address of every 1-dof joint by name."""
        return dict(self._qpos_adr), dict(self._dof_adr)

    def raw_state(self) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's qpos and qvel of the current step (read-only views; copy to keep)."""
        return self._data.qpos, self._data.qvel

    def joint_values(self) -> tuple[dict[str, float], dict[str, float]]:
        """Current qpos and qvel of every 1-dof joint by name (what observation messages carry)."""
        qpos, qvel = self._data.qpos, self._data.qvel
        return ({n: float(qpos[a]) for n, a in self._qpos_adr.items()},
                {n: float(qvel[a]) for n, a in self._dof_adr.items()})

    # --- PettingZoo parallel API ---
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self.reset_arrays(seed)
        return {a: obs[i].copy() for i, a in enumerate(self.possible_agents)}, {a: {} for a in self.possible_agents}

    def step(self, actions: dict[str, np.ndarray]):
        missing = set(self.possible_agents) - set(actions)
        if missing:
            raise MomaError(f"step() is missing actions for {sorted(missing)}")
        stacked = np.zeros((self.num_agents, self.spec.act_dim))
        for i, a in enumerate(self.possible_agents):
            act = np.asarray(actions[a], dtype=np.float64).reshape(-1)
            if act.shape[0] != self._act_spaces[a].shape[0]:
                raise MomaError(f"action for {a} has {act.shape[0]} values, expected {self._act_spaces[a].shape[0]}")
            stacked[i, : act.shape[0]] = act
        obs, reward, term, trunc = self.step_arrays(stacked)
        names = self.possible_agents
        return ({a: obs[i].copy() for i, a in enumerate(names)}, {a: reward.copy() for a in names},
                {a: term for a in names}, {a: trunc for a in names}, {a: {} for a in names})

    def render(self):
        return self.gym_env.render()

    def close(self):
        self.gym_env.close()


def make(task_id: str, seed: int | None = None, max_episode_steps: int = 1000, render_mode: str | None = None) -> MomaEnv:
    """Build the MOMA env for one of `TASKS`, or an external env by entry point (core.external_env). Raises
    MomaError for an unknown id."""
    if external_env.is_external(task_id):
        return external_env.ExternalEnv(task_id, seed=seed, max_episode_steps=max_episode_steps)
    return MomaEnv(task_id, seed=seed, max_episode_steps=max_episode_steps, render_mode=render_mode)


def task_spec(task_id: str) -> TaskSpec:
    """The TaskSpec of a task id (agents, observations, clips, padded sizes), as bundles store it."""
    env = make(task_id)
    spec = env.spec
    env.close()
    return spec
