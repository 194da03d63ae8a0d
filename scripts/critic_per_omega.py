"""What a run's critic believes along the simplex, against what another omega's policy actually achieves:

    python scripts/critic_per_omega.py runs/bundle-study/w23-g0.999-s0 [--reference 0.5] [--omegas 11]

Plays one deterministic episode (seed --seed) of the policy conditioned on the --reference omega (omega_0), then for
each omega w on the states s_t of its first half prints: the length of w's own episode from the same start; the
critic's value of w's own policy there, mean_t w.Q1(s_t, pi(s_t, w), w); and what the reference policy really
collects from s_t, scored by w, mean_t w.sum_k gamma^k r_{t+k} (the run's gamma; the episode's tail cut at its
end, hence the first half only). Where w's own episode ends early and its critic's value is far below the
reference's realised one, w's policy could do better by acting like the reference, and its critic does not know:
the paper's TD target bootstraps each omega from its own policy, so a part of the simplex that fails values
its states by that failure (the fixed point `--target-omegas` addresses). Needs the run's checkpoint (a bundle
holds no critic).
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

import numpy as np


def episode(env, policy, w: np.ndarray, seed: int, max_steps: int):
    """(observations [T, n, o], rewards [T, d]) of one deterministic episode of policy at w."""
    obs, states, rewards = env.reset_arrays(seed=seed).astype(np.float32), [], []
    for _ in range(max_steps):
        states.append(obs)
        obs, r, term, trunc = env.step_arrays(policy(obs[None], w[None])[0])
        obs = obs.astype(np.float32)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(states), np.array(rewards, dtype=np.float64)


def fail(message: str) -> None:
    print(f"critic_per_omega: error: {message}", file=sys.stderr)
    sys.exit(2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--reference", type=float, default=0.5, help="omega_0 of the policy whose states are scored")
    p.add_argument("--omegas", type=int, default=11)
    p.add_argument("--seed", type=int, default=10000)
    p.add_argument("--max-steps", type=int, default=1000)
    a = p.parse_args()
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    import torch

    from moma_ac.core import testbed
    from moma_ac.core.runs import load_run
    from moma_ac.util.errors import MomaError
    from moma_ac.core.networks import VectorCritics
    from moma_ac.core.training import actor_policy

    torch.set_num_threads(1)
    try:
        algo, spec, cfg, state = load_run(Path(a.run))
    except MomaError as e:
        fail(str(e))
    if spec.n_objectives != 2:
        fail("two objectives only (omega_0 spans the simplex)")
    gamma, env, policy = algo.cfg.gamma, testbed.make(cfg["run"]["task"]), actor_policy(algo.actor)
    ref_w = np.array([a.reference, 1 - a.reference], dtype=np.float32)
    states, rewards = episode(env, policy, ref_w, a.seed, a.max_steps)
    half = max(1, len(states) // 2)
    tail = np.array([gamma ** np.arange(len(rewards) - t) @ rewards[t:] for t in range(half)])  # [half, d]
    obs = torch.from_numpy(states[:half])
    print(f"{a.run} at {state['step']} steps, gamma {gamma}; reference omega_0 {a.reference}: {len(states)} steps, "
          f"returns {np.round(rewards.sum(0), 1)}")
    print("  omega_0  own steps  critic: w.Q(s, pi_w)  reference realises: w.G(s)")
    for w0 in np.linspace(1, 0, a.omegas):
        w = np.array([w0, 1 - w0], dtype=np.float32)
        own_steps = len(episode(env, policy, w, a.seed, a.max_steps)[0])
        wt = torch.tensor(w, dtype=torch.float32).expand(half, 2)
        with torch.no_grad():
            q = algo.critics(VectorCritics.inputs(obs, algo.actor(obs, wt), wt), members=1)[0].double().numpy()
        print(f"  {w0:.2f}     {own_steps:9d}  {float((q @ w).mean()):20.1f}  {float((tail @ w).mean()):26.1f}")
    env.close()


if __name__ == "__main__":
    main()
