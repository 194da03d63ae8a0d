"""Coverage-set evaluation (DESIGN.md): 100 equally spaced omegas x 5 deterministic episodes, plus the
paper's EUM set: the policy conditioned on each of 50 equally spaced omegas, 5 episodes each, from the same
start states. A utility omega that is exactly a coverage-set omega reuses its episodes (with 100 and 50
only the two extremes are shared); the others are evaluated.

The coverage-set episodes run as one batch (one batched policy call per step across every live episode),
the remaining utility episodes as a second one, so the coverage set does not depend on the EUM set.
`policy(obs [B, n, o] float32, w [B, d] float32) -> actions [B, n, a]` (numpy).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from moma_ac.core import metrics, testbed
from moma_ac.deploy.omega import equally_spaced

EVAL_SEED = 10_000  # episode e of every omega starts from reset(EVAL_SEED + e), in training and in moma-eval
Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class CoverageSet:
    weights: np.ndarray  # [W, d]
    returns: np.ndarray  # [W, d] mean undiscounted vector return per omega
    episode_returns: np.ndarray  # [W, E, d]
    front: np.ndarray  # undominated rows of `returns`
    utility_weights: np.ndarray  # [U, d] the EUM omegas
    utility_returns: np.ndarray  # [U, d] mean return of the policy conditioned on each

    def metrics(self) -> dict[str, float]:
        return metrics.all_metrics(self.front, self.utility_weights, self.utility_returns)


class EnvPool:
    """Reusable MomaEnv instances (building 500 envs costs seconds; evaluations reuse them)."""

    def __init__(self, task_id: str, max_episode_steps: int = 1000):
        self.task_id, self.max_episode_steps, self.envs = task_id, max_episode_steps, []

    def take(self, n: int) -> list[testbed.MomaEnv]:
        while len(self.envs) < n:
            self.envs.append(testbed.make(self.task_id, max_episode_steps=self.max_episode_steps))
        return self.envs[:n]


def run_episodes(policy: Policy, envs: list[testbed.MomaEnv], weights: np.ndarray, seeds: list[int],
                 visit: Callable[[np.ndarray, np.ndarray], None] | None = None) -> np.ndarray:
    """One deterministic episode per (env, weight row, seed), stepped together. Returns [B, d] returns.
    visit(obs of the live episodes [L, n, o] (a copy), their indices [L]) before each step: a recorder
    (distill.play keeps the visited observations)."""
    B = len(envs)
    obs = np.stack([env.reset_arrays(seed=s) for env, s in zip(envs, seeds)]).astype(np.float32)
    w = np.asarray(weights, dtype=np.float32)
    returns = np.zeros((B, w.shape[1]))
    live = np.arange(B)
    while len(live):
        live_obs = obs[live]
        if visit is not None:
            visit(live_obs, live)
        actions = policy(live_obs, w[live])
        still = []
        for k, b in enumerate(live):
            o, r, term, trunc = envs[b].step_arrays(actions[k])
            returns[b] += r
            obs[b] = o
            if not (term or trunc):
                still.append(b)
        live = np.array(still, dtype=np.int64)
    return returns


def evaluate(policy: Policy, task_id: str, n_weights: int = 100, episodes_per_weight: int = 5, seed: int = EVAL_SEED,
             batch_size: int | None = None, pool: EnvPool | None = None, n_objectives: int | None = None,
             max_episode_steps: int = 1000, workers: int = 1, policy_factory: Callable[[], Policy] | None = None,
             n_utility_weights: int = metrics.UTILITY_WEIGHTS) -> CoverageSet:
    """Coverage set and EUM set of `policy`. Episode e of every omega starts from reset(seed + e) (common
    random numbers).

    batch_size: episodes stepped together (default all W*E; 1 = one episode at a time).
    workers > 1: the episodes are split over that many processes (MuJoCo stepping is the bound once the
    policy is batched); `policy_factory` (picklable, e.g. functools.partial of a module-level function)
    rebuilds the policy in each worker. Results are deterministic for a given (batch_size, workers).
    Workers are spawned: a calling script needs the usual `if __name__ == "__main__":` guard.
    """
    d = n_objectives or len(testbed.check_task_id(task_id).objectives)
    if workers > 1 and policy_factory is None:
        raise ValueError("workers > 1 needs a picklable policy_factory")
    pool = pool or EnvPool(task_id, max_episode_steps)

    def mean_returns(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jobs = [(k, e) for k in range(len(weights)) for e in range(episodes_per_weight)]
        if not jobs:
            return np.zeros((0, d)), np.zeros((0, episodes_per_weight, d))
        if workers > 1:
            rets = _run_parallel(policy_factory, task_id, max_episode_steps, weights, jobs, seed, batch_size, workers)
        else:
            rets = _run_jobs(policy, pool, weights, jobs, seed, batch_size)
        ep = np.zeros((len(weights), episodes_per_weight, d))
        for (k, e), r in zip(jobs, rets):
            ep[k, e] = r
        return ep.mean(axis=1), ep

    weights = equally_spaced(n_weights, d)
    means, ep_returns = mean_returns(weights)
    u_weights = equally_spaced(n_utility_weights, d) if n_utility_weights else np.zeros((0, d))
    shared = [_row_index(weights, w) for w in u_weights]  # exactly equal omegas only
    todo = np.array([w for w, k in zip(u_weights, shared) if k is None]).reshape(-1, d)
    todo_means, _ = mean_returns(todo)
    fresh = iter(todo_means)
    u_returns = np.array([means[k] if k is not None else next(fresh) for k in shared]).reshape(-1, d)
    return CoverageSet(weights, means, ep_returns, metrics.pareto_front(means), u_weights, u_returns)


def evaluation_record(cs: CoverageSet) -> dict:
    """What runs and bundles store of an evaluation besides its metrics (JSON-ready lists)."""
    return {"front": cs.front.tolist(), "returns": cs.returns.tolist(),
            "utility_weights": cs.utility_weights.tolist(), "utility_returns": cs.utility_returns.tolist()}


def _row_index(rows: np.ndarray, row: np.ndarray) -> int | None:
    hits = np.flatnonzero((rows == row).all(axis=1))
    return int(hits[0]) if len(hits) else None


def _run_jobs(policy, pool: EnvPool, weights, jobs, seed: int, batch_size: int | None) -> np.ndarray:
    batch_size = batch_size or len(jobs)
    envs = pool.take(min(batch_size, len(jobs)))
    out = []
    for start in range(0, len(jobs), batch_size):
        chunk = jobs[start:start + batch_size]
        out.append(run_episodes(policy, envs[: len(chunk)], weights[[k for k, _ in chunk]], [seed + e for _, e in chunk]))
    return np.concatenate(out) if out else np.zeros((0, weights.shape[1]))


def _worker(args) -> np.ndarray:
    policy_factory, task_id, max_steps, weights, jobs, seed, batch_size = args
    import torch
    torch.set_num_threads(1)
    return _run_jobs(policy_factory(), EnvPool(task_id, max_steps), weights, jobs, seed, batch_size)


def _run_parallel(policy_factory, task_id, max_steps, weights, jobs, seed, batch_size, workers) -> np.ndarray:
    import multiprocessing as mp

    parts = [jobs[w::workers] for w in range(workers)]  # interleaved: every worker gets every omega range
    with mp.get_context("spawn").Pool(workers) as p:
        rets = p.map(_worker, [(policy_factory, task_id, max_steps, weights, part, seed,
                                batch_size and max(1, batch_size // workers)) for part in parts])
    out = np.zeros((len(jobs), weights.shape[1]))
    for w, r in enumerate(rets):
        out[w::workers] = r
    return out


def bundle_team_policy(path: str) -> Policy:
    """The team policy of a bundle as moma-eval evaluates it (torch_team_policy); a picklable policy factory
    target too (functools.partial(bundle_team_policy, p))."""
    from moma_ac.deploy import bundle
    return torch_team_policy(bundle.load_team(path))


def torch_team_policy(agents: list) -> Policy:
    """obs [B, n, o], w [B, d] -> actions [B, n, a] of a bundle's agents (deploy.bundle.load_team), each agent's
    inputs prepared by its own AgentPolicy.inputs (the manifest's observation clip, omega on the simplex: the rules
    of every path), then its torch modules (networks.agent_modules): bit-identical to the training actor, so a
    bundle evaluates to its run's figures. (deploy.bundle.team_policy is the same in numpy: float32 round-off
    apart, and episodes on a chaotic gait can part on round-off.)"""
    import torch

    from moma_ac.core.networks import agent_action, agent_modules

    modules = [agent_modules(a) for a in agents]
    act_dim = max(a.spec.act_dim for a in agents)

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        out = np.zeros((obs.shape[0], len(agents), act_dim), dtype=np.float32)
        for i, (agent, (trunk, head)) in enumerate(zip(agents, modules)):
            x, wi, _ = agent.inputs(obs[:, i], w)
            with torch.no_grad():
                out[:, i, : agent.spec.act_dim] = agent_action(trunk, head, torch.from_numpy(x),
                                                               torch.from_numpy(wi)).numpy()
        return out
    return policy


def random_policy(act_dim: int, n_agents: int, seed: int = 0) -> Policy:
    rng = np.random.default_rng(seed)

    def policy(obs, w):
        return rng.uniform(-1, 1, (obs.shape[0], n_agents, act_dim)).astype(np.float32)
    return policy
