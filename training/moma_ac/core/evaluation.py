"""Coverage-set evaluation (DESIGN.md): 100 equally spaced omegas x 5 deterministic episodes, plus the
paper's EUM set: the policy conditioned on each of 50 equally spaced omegas, 5 episodes each, from the same
start states. A utility omega that is exactly a coverage-set omega reuses its episodes (with 100 and 50
only the two extremes are shared); the others are evaluated.

The coverage-set episodes run as one batch (one batched policy call per step across every live episode),
the remaining utility episodes as a second one, so the coverage set does not depend on the EUM set.
`policy(obs [B, n, o] float32, w [B, d] float32) -> actions [B, n, a]` (numpy).

That is the report protocol; PROTOCOLS names it beside the selection protocol (every choice, on other starts and
omegas) and the held-out one (issue 40; docs/training.md, *Protocols*).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from moma_ac.core import metrics, testbed
from moma_ac.deploy.omega import equally_spaced
from moma_ac.util.errors import MomaError

EVAL_SEED = 10_000  # episode e of every omega starts from reset(EVAL_SEED + e), in training and in moma-eval
SELECT_SEED = 20_000  # the selection protocol's starts: every choice (distillation's candidates, variants, best-of-N)
HELDOUT_SEED = 50_000  # the held-out protocol's starts: figures of a later session, never a choice
SEED_SPAN = 10_000  # a protocol's episodes e < SEED_SPAN: its starts [seed, seed + episodes) stay in its own range
Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Protocol:
    """A named evaluation protocol: its start states (episode e of every omega starts from reset(seed + e)), episodes
    per omega and its omegas (`grid`: "grid" equally spaced with the extremes, "quarter" n equal cells of [0, 1] each
    at its quarter point (d = 2), "midpoints" the n - 1 midpoints between equally spaced ones (d = 2); omega_set)."""

    name: str
    seed: int
    episodes: int
    weights: int  # coverage-set omegas (n of omega_set)
    utility_weights: int  # EUM omegas (n of omega_set)
    grid: str

    def coverage_omegas(self, d: int, n: int | None = None) -> np.ndarray:
        return omega_set(self.grid, self.weights if n is None else n, d)

    def utility_omegas(self, d: int, n: int | None = None) -> np.ndarray:
        return omega_set(self.grid, self.utility_weights if n is None else n, d)

    def seeds(self, episodes: int | None = None) -> range:
        return range(self.seed, self.seed + (self.episodes if episodes is None else episodes))


# report: the README's and every bundle's recorded figures (today's protocol, never used for a choice);
# select: every choice (moma-distill's candidates and teacher choice, study variants, best-of-N), on starts and
# omegas of neither other protocol; heldout: the midpoints of the 50-omega grid from fresh starts, for a later
# session's held-out figures. tests/core/test_evaluation.py pins that the three share no start and no omega.
PROTOCOLS: dict[str, Protocol] = {
    "report": Protocol("report", EVAL_SEED, 5, 100, metrics.UTILITY_WEIGHTS, "grid"),
    "select": Protocol("select", SELECT_SEED, 5, 100, metrics.UTILITY_WEIGHTS, "quarter"),
    "heldout": Protocol("heldout", HELDOUT_SEED, 10, 100, metrics.UTILITY_WEIGHTS, "midpoints"),
}
REPORT, SELECT, HELDOUT = PROTOCOLS["report"], PROTOCOLS["select"], PROTOCOLS["heldout"]
_GRID_SEED = {"quarter": 2, "midpoints": 3}  # d > 2: uniform draws on the simplex, one seed per grid


def omega_set(grid: str, n: int, d: int) -> np.ndarray:
    """The omegas [n', d] of a protocol's grid. d = 2, (t, 1 - t) with t descending: "grid" equally_spaced(n) (t =
    k / (n - 1), the extremes included); "quarter" t = 1 - (k + 1/4) / n (n omegas; over 4n t's numerator is odd,
    so for any n no t is j / m or (j + 1/2) / m, m = 99 or 49, a report or held-out omega); "midpoints"
    t = (k + 1/2) / (n - 1) (n - 1 omegas: those between equally_spaced(n)'s). d > 2: "grid" is equally_spaced's
    Riesz-energy directions, the others n uniform draws on the simplex with a seed per grid. selection_omegas
    checks the selection protocol's against the others."""
    if grid == "grid" or d == 1:
        return equally_spaced(n, d)
    if grid not in _GRID_SEED:
        raise MomaError(f"unknown omega grid {grid!r}: grid, quarter or midpoints")
    if d == 2:
        if grid == "quarter":
            t = 1.0 - (np.arange(n) + 0.25) / n
        else:
            if n < 2:
                raise MomaError(f"the midpoints of n = {n} omegas are none")
            t = 1.0 - (np.arange(n - 1) + 0.5) / (n - 1)
        return np.stack([t, 1.0 - t], axis=1)
    # pymoo's energy directions put the same points on the simplex's edges whatever their seed: uniform draws instead
    return np.random.default_rng(_GRID_SEED[grid]).dirichlet(np.ones(d), size=n)


def selection_omegas(n: int, d: int) -> np.ndarray:
    """The selection protocol's n-omega set, refused (MomaError) where it meets an omega of the report protocol
    (its 100 coverage + 50 EUM omegas) or of the held-out one: a choice is never made on a reported omega."""
    w = omega_set(SELECT.grid, n, d)
    others = np.concatenate([f(d) for p in (REPORT, HELDOUT) for f in (p.coverage_omegas, p.utility_omegas)])
    if len(w) and (np.abs(w[:, None] - others[None]).max(-1) < 1e-9).any():
        raise MomaError(f"{n} selection omegas meet a report or held-out omega: choose another count")
    return w


@dataclass
class CoverageSet:
    weights: np.ndarray  # [W, d]
    returns: np.ndarray  # [W, d] mean undiscounted vector return per omega
    episode_returns: np.ndarray  # [W, E, d]
    front: np.ndarray  # undominated rows of `returns`
    utility_weights: np.ndarray  # [U, d] the EUM omegas
    utility_returns: np.ndarray  # [U, d] mean return of the policy conditioned on each
    selection_returns: np.ndarray | None = None  # [W, d] the same omegas' returns on the selection starts (debiased)

    def metrics(self) -> dict[str, float]:
        """metrics.all_metrics; with selection_returns also eu_cs_debiased and consistency_debiased (metrics.debiased)."""
        m = metrics.all_metrics(self.front, self.utility_weights, self.utility_returns)
        if self.selection_returns is not None:
            m.update(metrics.debiased(m["eum"], self.utility_weights, self.selection_returns, self.returns))
        return m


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
             n_utility_weights: int = metrics.UTILITY_WEIGHTS, grid: str = "grid",
             debiased: Protocol | None = None, on_progress: Callable[[float, int], None] | None = None) -> CoverageSet:
    """Coverage set and EUM set of `policy`. Episode e of every omega starts from reset(seed + e) (common
    random numbers). grid: the omegas' grid (omega_set; "grid", the default, is the report protocol's).
    debiased (a protocol, SELECT): the coverage omegas evaluated once more from its starts and episodes, so each
    utility omega's front point is chosen there and measured here (CoverageSet.selection_returns, eu_cs_debiased).

    batch_size: episodes stepped together (default all W*E; 1 = one episode at a time).
    workers > 1: the episodes are split over that many processes (MuJoCo stepping is the bound once the
    policy is batched); `policy_factory` (picklable, e.g. functools.partial of a module-level function)
    rebuilds the policy in each worker. Results are deterministic for a given (batch_size, workers).
    Workers are spawned: a calling script needs the usual `if __name__ == "__main__":` guard.
    on_progress(omegas_done, omegas_total) after each batched step (single process): a progress bar's feed, in
    omegas (one omega = episodes_per_weight episodes of max_episode_steps; an episode that ends early counts whole
    at the end of its batch).
    """
    d = n_objectives or len(testbed.check_task_id(task_id).objectives)
    if workers > 1 and policy_factory is None:
        raise ValueError("workers > 1 needs a picklable policy_factory")
    pool = pool or EnvPool(task_id, max_episode_steps)

    if debiased is not None and debiased.seed == seed:
        raise MomaError("debiased: the front points are chosen on other starts than the ones they are measured on")

    weights = omega_set(grid, n_weights, d)
    u_weights = omega_set(grid, n_utility_weights, d) if n_utility_weights else np.zeros((0, d))
    shared = [_row_index(weights, w) for w in u_weights]  # exactly equal omegas only
    todo = np.array([w for w, k in zip(u_weights, shared) if k is None]).reshape(-1, d)
    total = len(weights) + len(todo) + (len(weights) if debiased is not None else 0)
    finished = [0]  # omegas whose episodes are done

    def mean_returns(weights: np.ndarray, seed: int = seed,
                     episodes_per_weight: int = episodes_per_weight) -> tuple[np.ndarray, np.ndarray]:
        jobs = [(k, e) for k in range(len(weights)) for e in range(episodes_per_weight)]
        if not jobs:
            return np.zeros((0, d)), np.zeros((0, episodes_per_weight, d))
        if workers > 1:
            rets = _run_parallel(policy_factory, task_id, max_episode_steps, weights, jobs, seed, batch_size, workers)
        else:
            steps, per_omega = [0], episodes_per_weight * max_episode_steps

            def stepped(live: int) -> None:  # integer steps: never past these omegas' end, never backwards
                steps[0] += live
                on_progress(finished[0] + min(steps[0] / per_omega, len(weights)), total)
            rets = _run_jobs(policy, pool, weights, jobs, seed, batch_size, stepped if on_progress else None)
        if on_progress:  # exact once these omegas are done (episodes that ended early counted whole)
            finished[0] += len(weights)
            on_progress(float(finished[0]), total)
        ep = np.zeros((len(weights), episodes_per_weight, d))
        for (k, e), r in zip(jobs, rets):
            ep[k, e] = r
        return ep.mean(axis=1), ep

    means, ep_returns = mean_returns(weights)
    todo_means, _ = mean_returns(todo)
    fresh = iter(todo_means)
    u_returns = np.array([means[k] if k is not None else next(fresh) for k in shared]).reshape(-1, d)
    chosen_on = mean_returns(weights, debiased.seed, debiased.episodes)[0] if debiased is not None else None
    return CoverageSet(weights, means, ep_returns, metrics.pareto_front(means), u_weights, u_returns, chosen_on)


def evaluate_protocol(policy: Policy, task_id: str, protocol: Protocol | str = "report", debiased: bool = False,
                      n_weights: int | None = None, n_utility_weights: int | None = None,
                      episodes_per_weight: int | None = None, **kw) -> CoverageSet:
    """evaluate() at a named protocol's starts, episodes and omegas (the counts overridable); debiased: plus
    eu_cs_debiased, its front points chosen on the selection protocol's starts (not with protocol select)."""
    p = PROTOCOLS[protocol] if isinstance(protocol, str) else protocol
    if debiased and p.seed == SELECT.seed:
        raise MomaError("--debiased chooses on the selection protocol's starts: evaluate at report or heldout")
    return evaluate(policy, task_id, p.weights if n_weights is None else n_weights,
                    p.episodes if episodes_per_weight is None else episodes_per_weight, seed=p.seed,
                    n_utility_weights=p.utility_weights if n_utility_weights is None else n_utility_weights,
                    grid=p.grid, debiased=SELECT if debiased else None, **kw)


def evaluation_record(cs: CoverageSet) -> dict:
    """What runs and bundles store of an evaluation besides its metrics (JSON-ready lists)."""
    return {"front": cs.front.tolist(), "returns": cs.returns.tolist(),
            "utility_weights": cs.utility_weights.tolist(), "utility_returns": cs.utility_returns.tolist()}


def _row_index(rows: np.ndarray, row: np.ndarray) -> int | None:
    hits = np.flatnonzero((rows == row).all(axis=1))
    return int(hits[0]) if len(hits) else None


def _run_jobs(policy, pool: EnvPool, weights, jobs, seed: int, batch_size: int | None,
              stepped: Callable[[int], None] | None = None) -> np.ndarray:
    batch_size = batch_size or len(jobs)
    envs = pool.take(min(batch_size, len(jobs)))
    visit = (lambda obs, live: stepped(len(live))) if stepped else None
    out = []
    for start in range(0, len(jobs), batch_size):
        chunk = jobs[start:start + batch_size]
        out.append(run_episodes(policy, envs[: len(chunk)], weights[[k for k, _ in chunk]], [seed + e for _, e in chunk],
                                visit=visit))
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
