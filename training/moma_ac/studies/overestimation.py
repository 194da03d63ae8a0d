"""Utility-overestimation study: how far the critic's omega-scalarised estimate is above the realised
discounted utility. For a sampled omega and timestep t of a deterministic rollout:
    error = min_c w.Q_c(o_t, pi(o_t, w), w) - sum_{k >= t} gamma^(k - t) w.r_k
(the min over twins for TD3, the single critic for DDPG). Reported as mean, std and both one-sided
t-test p-values (mean > 0: optimistic, mean < 0: conservative). The paper tests in the direction of its
hypothesis for each algorithm: conservative for MOMA-TD3, optimistic for MOMA-DDPG (`PAPER_HYPOTHESIS`)."""
from __future__ import annotations

import numpy as np
import torch

from moma_ac.core.networks import VectorCritics
from moma_ac.deploy.omega import sample_simplex
from moma_ac.core.testbed import make


def discounted_from(utilities: np.ndarray, t: int, gamma: float) -> float:
    """sum_{k >= t} gamma^(k - t) u_k."""
    tail = np.asarray(utilities[t:], dtype=np.float64)
    return float((gamma ** np.arange(len(tail)) * tail).sum())


# the one-sided alternative the paper tests for each algorithm (its hypothesis about the utility error)
PAPER_HYPOTHESIS = {"moma-td3": "less", "moma-ddpg": "greater"}
HYPOTHESIS_WORDS = {"less": "conservative (mean error < 0)", "greater": "optimistic (mean error > 0)"}


def summarise(errors, algo: str | None = None) -> dict:
    """mean, std, n and both one-sided p-values; with `algo`, which one is the paper's test for it."""
    from scipy import stats

    e = np.asarray(errors, dtype=np.float64)
    out = {"mean": float(e.mean()), "std": float(e.std(ddof=1)) if len(e) > 1 else 0.0, "n": int(len(e)),
           "p_greater": float(stats.ttest_1samp(e, 0.0, alternative="greater").pvalue),
           "p_less": float(stats.ttest_1samp(e, 0.0, alternative="less").pvalue)}
    if algo in PAPER_HYPOTHESIS:
        alt = PAPER_HYPOTHESIS[algo]
        out.update(algo=algo, paper_alternative=alt, paper_hypothesis=HYPOTHESIS_WORDS[alt], p_paper=out[f"p_{alt}"])
    return out


def describe(res: dict) -> str:
    """One line: the error and both one-sided tests, the paper's marked."""
    mark = lambda alt: " (the paper's test)" if res.get("paper_alternative") == alt else ""
    return (f"utility error mean {res['mean']:.2f} std {res['std']:.2f} (n={res['n']}); one-sided p: "
            f"optimistic (> 0) {res['p_greater']:.3g}{mark('greater')}, conservative (< 0) {res['p_less']:.3g}{mark('less')}")


@torch.no_grad()
def scalarised_estimate(critics: VectorCritics, obs: np.ndarray, actions: np.ndarray, w: np.ndarray) -> float:
    """min over critics of w.Q_c(o, a, w) for one joint observation [n, o] and action [n, a]."""
    o, a = torch.from_numpy(obs[None].astype(np.float32)), torch.from_numpy(actions[None].astype(np.float32))
    wt = torch.from_numpy(w[None].astype(np.float32))
    q = critics(VectorCritics.inputs(o, a, wt))  # [C, 1, d]
    return float((q[:, 0] * wt).sum(-1).min())


@torch.no_grad()
def study(actor, critics, task_id: str, n_samples: int = 100, gamma: float = 0.99, seed: int = 0,
          max_episode_steps: int = 1000, algo: str | None = None) -> dict:
    rng = np.random.default_rng(seed)
    env = make(task_id, max_episode_steps=max_episode_steps)
    d = env.spec.n_objectives
    estimates, realised = [], []
    for k in range(n_samples):
        w = sample_simplex(rng, d).astype(np.float64)
        obs = env.reset_arrays(seed=seed + k).astype(np.float32)
        observations, actions, utilities = [], [], []
        done = False
        while not done:  # the whole deterministic episode, then a uniformly drawn step of it
            a = actor(torch.from_numpy(obs[None]), torch.from_numpy(w[None].astype(np.float32)))[0].numpy()
            observations.append(obs)
            actions.append(a)
            obs, r, term, trunc = env.step_arrays(a)
            obs = obs.astype(np.float32)
            utilities.append(float(w @ r))
            done = term or trunc
        t = int(rng.integers(len(utilities)))
        # a truncated episode's tail is cut at the time limit, as in the paper's protocol
        estimates.append(scalarised_estimate(critics, observations[t], actions[t], w))
        realised.append(discounted_from(utilities, t, gamma))
    errors = [e - r for e, r in zip(estimates, realised)]
    return {**summarise(errors, algo), "errors": errors, "estimates": estimates, "realised": realised}
