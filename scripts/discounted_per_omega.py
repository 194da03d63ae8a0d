"""Is a bundle's weak omega a training-objective optimum? Runs the policy conditioned on each of --omegas equally
spaced omegas, keeps each episode's per-step reward vectors, and scores every policy at every omega w by w's
utility of its gamma-discounted return (what TD3 maximises) and of its plain return (what EUM scores). For each
w it prints the own policy's score against the best policy's, 1 - regret / |best| (own / best where best > 0):
near 1 under gamma but low undiscounted says the critic's horizon, not the actor, makes that omega underdeliver
(falling early costs little once discounted), and which omega's policy would serve it better:

    python scripts/discounted_per_omega.py bundles/Walker2d-2x3 [--omegas 11] [--gammas 0.99 0.995 0.999 1]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """[T, d] per-step rewards -> [d] sum_t gamma^t r_t."""
    return (gamma ** np.arange(len(rewards)) @ rewards)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bundle")
    p.add_argument("--omegas", type=int, default=11)
    p.add_argument("--seeds", type=int, nargs="+", default=[10000, 10001], help="episode start seeds (reset)")
    p.add_argument("--gammas", type=float, nargs="+", default=[0.99, 0.995, 0.999, 1.0])
    p.add_argument("--max-steps", type=int, default=1000)
    a = p.parse_args()
    import torch

    from moma_ac import bundle, testbed
    from moma_ac.errors import MomaError
    from moma_ac.evaluation import bundle_team_policy

    torch.set_num_threads(1)
    try:
        task = bundle.read_manifest(a.bundle)["task_id"]
        policy = bundle_team_policy(a.bundle)
    except MomaError as e:
        print(f"discounted_per_omega: error: {e}", file=sys.stderr)
        sys.exit(2)
    if testbed.task_spec(task).n_objectives != 2:
        print("discounted_per_omega: error: two-objective tasks only", file=sys.stderr)
        sys.exit(2)
    omegas = np.array([[w0, 1.0 - w0] for w0 in np.linspace(1.0, 0.0, a.omegas)])
    episodes = []  # per policy: list of [T, d] reward arrays, one per seed
    for omega in omegas:
        runs = []
        for seed in a.seeds:
            env = testbed.make(task, max_episode_steps=a.max_steps)
            obs, done, rewards = env.reset_arrays(seed=seed).astype(np.float32), False, []
            while not done:
                obs, r, term, trunc = env.step_arrays(policy(obs[None], omega[None].astype(np.float32))[0])
                obs, done = obs.astype(np.float32), term or trunc
                rewards.append(r)
            runs.append(np.asarray(rewards, dtype=np.float64))
        episodes.append(runs)
    lengths = [[len(r) for r in runs] for runs in episodes]
    print(f"{task}: own policy's score at each omega, 1 - regret / |best| against the best of {a.omegas} policies, "
          f"seeds {a.seeds}; episode steps of {a.max_steps}")
    print("  omega_0  steps        " + "  ".join(f"gamma {g:<6g}" for g in a.gammas))
    for i, w in enumerate(omegas):
        cells = []
        for g in a.gammas:
            utility = np.array([np.mean([w @ discounted(r, g) for r in runs]) for runs in episodes])
            best = int(np.argmax(utility))
            # own / best where best > 0; 1 - regret / |best| in general (a utility can be negative)
            cells.append(f"{1 - (utility[best] - utility[i]) / abs(utility[best]):5.2f} ({omegas[best][0]:.1f})")
        print(f"  {w[0]:.2f}     {str(lengths[i]):12s} " + "  ".join(f"{c:12s}" for c in cells))
    print("(in brackets: omega_0 of the best policy for that row's omega)")


if __name__ == "__main__":
    main()
