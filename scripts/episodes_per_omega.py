"""How a bundle behaves along the simplex: for each of --omegas equally spaced omegas (omega_0 from 1 to 0), the
length of each deterministic episode (a fall ends one before --max-steps) and its mean returns. Finds where a
policy falls or stands still, which consistency alone does not say:

    python scripts/episodes_per_omega.py bundles/Walker2d-2x3 [--omegas 11] [--seeds 10000 10001]

--omega0 V ... (two objectives) takes those omega_0 values instead (a distillation target's omega, say), and
--seeds-from S --episodes N the seeds S .. S+N-1 (a fall rate: each line ends with the falls out of N).

--batched plays every episode of every omega stepped together, as moma-eval and moma-distill do (the same returns
as evaluation.evaluate for those seeds); by default each episode is played alone, as a policy node does. Where a
gait is chaotic the two differ: the batch's float round-off alone decides some falls (Walker2d's walking gaits).
--compare plays both ways and prints, after each omega's line (one at a time), the batched steps and falls, and
at the end how many episodes fall in one way only.

With --gammas G ... (two objectives) it also scores every omega's policy at every omega w by w's utility of its
G-discounted return (what TD3 maximises) and of its plain return (G = 1, what EUM scores), and prints for each w
the own policy's score against the best policy's, 1 - regret / |best| (own / best where best > 0). Near 1
discounted but low undiscounted says the critic's horizon, not the actor, makes that omega underdeliver (falling
early costs little once discounted), and which omega's policy would serve it better:

    python scripts/episodes_per_omega.py bundles/Walker2d-2x3 --gammas 0.99 0.995 0.999 1
"""
from __future__ import annotations

import argparse
import signal
import sys

import numpy as np


def discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """[T, d] per-step rewards -> [d] sum_t gamma^t r_t."""
    return gamma ** np.arange(len(rewards)) @ rewards


def print_scores(omegas: np.ndarray, episodes: list[list[np.ndarray]], gammas: list[float]) -> None:
    print(f"own policy's score at each omega, 1 - regret / |best| against the best of {len(omegas)} policies "
          "(in brackets: the best policy's omega_0)")
    print("  omega_0  " + "  ".join(f"gamma {g:<6g}" for g in gammas))
    # [gamma, policy, d] mean discounted returns, once: a utility is linear in them
    returns = np.array([[np.mean([discounted(r, g) for r in runs], axis=0) for runs in episodes] for g in gammas])
    for i, w in enumerate(omegas):
        cells = []
        for utility in returns @ w:  # per gamma: each policy's utility at w
            best = int(np.argmax(utility))
            cells.append(f"{1 - (utility[best] - utility[i]) / abs(utility[best]):5.2f} ({omegas[best][0]:.1f})")
        print(f"  {w[0]:.2f}     " + "  ".join(f"{c:12s}" for c in cells))


def alone(policy, task: str, omega: np.ndarray, seed: int, max_steps: int) -> np.ndarray:
    """One episode played by itself (batch of one, as a policy node acts): its [T, d] rewards."""
    from moma_ac.core import testbed

    env = testbed.make(task, max_episode_steps=max_steps)
    obs, done, rewards = env.reset_arrays(seed=seed).astype(np.float32), False, []
    while not done:
        obs, r, term, trunc = env.step_arrays(policy(obs[None], omega[None].astype(np.float32))[0])
        obs, done = obs.astype(np.float32), term or trunc
        rewards.append(r)
    return np.asarray(rewards, dtype=np.float64)


def batched(policy, task: str, omegas: np.ndarray, seeds: list[int], max_steps: int):
    """Every (omega, seed) episode stepped together, in evaluate()'s order: lengths [W, E], returns [W, E, d]."""
    from moma_ac.core.evaluation import EnvPool, run_episodes

    jobs = [(k, s) for k in range(len(omegas)) for s in seeds]
    lengths = np.zeros(len(jobs), dtype=np.int64)

    def count(_obs, live):
        lengths[live] += 1

    envs = EnvPool(task, max_steps).take(len(jobs))
    returns = run_episodes(policy, envs, omegas[[k for k, _ in jobs]].astype(np.float32), [s for _, s in jobs],
                           visit=count)
    return lengths.reshape(len(omegas), len(seeds)), returns.reshape(len(omegas), len(seeds), -1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bundle")
    p.add_argument("--omegas", type=int, default=11)
    p.add_argument("--omega0", type=float, nargs="+", help="these omega_0 values instead (two objectives)")
    p.add_argument("--seeds", type=int, nargs="+", default=[10000, 10001], help="episode start seeds (reset)")
    p.add_argument("--seeds-from", type=int, help="with --episodes N: the seeds S .. S+N-1 instead of --seeds")
    p.add_argument("--episodes", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--batched", action="store_true", help="step all episodes together (moma-eval's way)")
    p.add_argument("--compare", action="store_true", help="play one at a time and batched; count the falls that differ")
    p.add_argument("--gammas", type=float, nargs="+", default=[],
                   help="also score each omega's policy at every omega under these discounts (1 = plain returns)")
    a = p.parse_args()
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `| head` ends it quietly, like any Unix filter
    import torch

    from moma_ac.deploy import bundle
    from moma_ac.core import testbed
    from moma_ac.util.errors import MomaError
    from moma_ac.core.evaluation import bundle_team_policy

    torch.set_num_threads(1)
    try:
        task = bundle.read_manifest(a.bundle)["task_id"]
        policy = bundle_team_policy(a.bundle)
    except MomaError as e:
        print(f"episodes_per_omega: error: {e}", file=sys.stderr)
        sys.exit(2)
    for flag, bad in (("--gammas", a.gammas), ("--omega0", a.omega0)):
        if bad and testbed.task_spec(task).n_objectives != 2:
            print(f"episodes_per_omega: error: {flag} needs a two-objective task", file=sys.stderr)
            sys.exit(2)
    if a.omega0 and not all(0.0 <= v <= 1.0 for v in a.omega0):
        print(f"episodes_per_omega: error: --omega0 values are in [0, 1], got {a.omega0}", file=sys.stderr)
        sys.exit(2)
    if (a.seeds_from is None) != (a.episodes < 1):
        print("episodes_per_omega: error: --seeds-from S and --episodes N (>= 1) go together", file=sys.stderr)
        sys.exit(2)
    if a.batched and (a.gammas or a.compare):
        print("episodes_per_omega: error: --gammas needs each step's rewards and --compare plays both ways: "
              "not with --batched", file=sys.stderr)
        sys.exit(2)
    if a.seeds_from is not None:
        a.seeds = list(range(a.seeds_from, a.seeds_from + a.episodes))
    print(f"{task}: episode steps (of {a.max_steps}) and mean returns per omega, seeds {a.seeds}")
    omega0 = a.omega0 if a.omega0 else np.linspace(1.0, 0.0, a.omegas)
    omegas = np.array([[w0, 1.0 - w0] for w0 in omega0])
    if a.batched:
        lengths, returns = batched(policy, task, omegas, a.seeds, a.max_steps)
    else:
        from tqdm import tqdm

        # one at a time is the slow way (minutes for 100 omegas): a bar on stderr, stdout stays the table
        episodes = [[alone(policy, task, omega, seed, a.max_steps) for seed in a.seeds]
                    for omega in tqdm(omegas, desc="playing alone", unit="omega", file=sys.stderr, mininterval=1.0)]
        lengths = np.array([[len(r) for r in runs] for runs in episodes])
        returns = np.array([[r.sum(axis=0) for r in runs] for runs in episodes])
    other = batched(policy, task, omegas, a.seeds, a.max_steps)[0] if a.compare else None
    for k, (omega, steps, rets) in enumerate(zip(omegas, lengths, returns)):
        falls = int((steps < a.max_steps).sum())  # the cap truncates; anything shorter terminated
        line = (f"  omega_0 {omega[0]:.{3 if a.omega0 else 2}f}: steps {steps.tolist()}, returns "
                f"{np.round(rets.mean(axis=0), 1).tolist()}, falls {falls}/{len(steps)}")
        if other is not None:
            line += f" | batched: steps {other[k].tolist()}, falls {int((other[k] < a.max_steps).sum())}/{len(steps)}"
        print(line)
    if other is not None:
        fell, fell_batched = lengths < a.max_steps, other < a.max_steps
        print(f"falls one at a time {fell.sum()}, batched {fell_batched.sum()}, of {lengths.size} episodes; the fall "
              f"differs in {(fell != fell_batched).sum()}, the length in {(lengths != other).sum()}")
    if a.gammas:
        print_scores(omegas, episodes, a.gammas)


if __name__ == "__main__":
    main()
