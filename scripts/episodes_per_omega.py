"""How a bundle behaves along the simplex: for each of --omegas equally spaced omegas (omega_0 from 1 to 0), the
length of each deterministic episode (a fall ends one before --max-steps) and its mean returns. Finds where a
policy falls or stands still, which consistency alone does not say:

    python scripts/episodes_per_omega.py bundles/Walker2d-2x3 [--omegas 11] [--seeds 10000 10001]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bundle")
    p.add_argument("--omegas", type=int, default=11)
    p.add_argument("--seeds", type=int, nargs="+", default=[10000, 10001], help="episode start seeds (reset)")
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
        print(f"episodes_per_omega: error: {e}", file=sys.stderr)
        sys.exit(2)
    print(f"{task}: episode steps (of {a.max_steps}) and mean returns per omega, seeds {a.seeds}")
    for w0 in np.linspace(1.0, 0.0, a.omegas):
        omega = np.array([[w0, 1.0 - w0]], dtype=np.float32)
        steps, returns = [], []
        for seed in a.seeds:
            env = testbed.make(task, max_episode_steps=a.max_steps)
            obs, ret, n, done = env.reset_arrays(seed=seed).astype(np.float32), 0.0, 0, False
            while not done:
                obs, r, term, trunc = env.step_arrays(policy(obs[None], omega)[0])
                obs, ret, n, done = obs.astype(np.float32), ret + r, n + 1, term or trunc
            steps.append(n)
            returns.append(ret)
        print(f"  omega_0 {w0:.2f}: steps {steps}, returns {np.round(np.mean(returns, axis=0), 1).tolist()}")


if __name__ == "__main__":
    main()
