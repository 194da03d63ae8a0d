"""End-to-end moma-train throughput, and batched vs one-at-a-time coverage-set evaluation.

    python bench/train.py [--steps 20000] [--weights 20 --episodes 5]
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--learning-starts", type=int, default=5_000)
    p.add_argument("--weights", type=int, default=20)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--episode-steps", type=int, default=200)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--workers", type=int, default=2, help="processes of the parallel evaluation")
    p.add_argument("--batch-sizes", type=int, nargs="*", default=[],
                   help="also time the evaluation at these batch sizes (episodes stepped together)")
    p.add_argument("--precisions", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"],
                   help="update precisions of the moma-train loop (--update-precision)")
    args = p.parse_args()
    import torch

    from moma_ac.core.algos import make_config
    from moma_ac.core.evaluation import evaluate
    from moma_ac.core.training import RunConfig, Trainer, actor_policy

    torch.set_num_threads(args.threads)
    for precision in args.precisions:
        with tempfile.TemporaryDirectory() as out:
            run = RunConfig(task="HalfCheetah-2x3", steps=args.steps, out=out, eval_every_episodes=10 ** 9,
                            eval_weights=1, eval_episodes=1, max_episode_steps=1000, threads=args.threads)
            config = make_config("moma-td3", learning_starts=args.learning_starts, update_precision=precision)
            trainer = Trainer(run, config, progress=False)
            t = time.perf_counter()
            while trainer.state["step"] < args.steps:
                trainer.run_episode()
            sps = args.steps / (time.perf_counter() - t)
            print(f"train_env_steps_per_s={sps:.1f} (moma-train loop: acting + stepping + updating, HalfCheetah-2x3, "
                  f"{args.steps} steps incl. {args.learning_starts} random, {args.threads} thread, {precision} update)",
                  flush=True)
    policy = actor_policy(trainer.algo.actor)  # the last loop's actor serves the evaluation benchmark
    n = args.weights * args.episodes
    kw = dict(n_weights=args.weights, episodes_per_weight=args.episodes, max_episode_steps=args.episode_steps)
    evaluate(policy, "HalfCheetah-2x3", **dict(kw, n_weights=2, episodes_per_weight=1))  # warm-up
    t = time.perf_counter()
    batched = evaluate(policy, "HalfCheetah-2x3", **kw)
    tb = time.perf_counter() - t
    t = time.perf_counter()
    single = evaluate(policy, "HalfCheetah-2x3", batch_size=1, **kw)
    ts = time.perf_counter() - t
    diff = np.abs(batched.returns - single.returns).max()
    print(f"eval_batched_speedup={ts / tb:.2f} (batched {n / tb:.2f} episodes/s, one at a time {n / ts:.2f} episodes/s, "
          f"{n} episodes x {args.episode_steps} steps, 1 process; max |return difference| {diff:.3g})", flush=True)
    for bs in args.batch_sizes:
        t = time.perf_counter()
        evaluate(policy, "HalfCheetah-2x3", batch_size=bs, **kw)
        tb_k = time.perf_counter() - t
        print(f"eval_batch_speedup={ts / tb_k:.2f} (batch of {bs}: {n / tb_k:.2f} episodes/s, one at a time "
              f"{n / ts:.2f} episodes/s)", flush=True)
    import functools

    from moma_ac.deploy import bundle
    from moma_ac.core.evaluation import bundle_team_policy
    with tempfile.TemporaryDirectory() as tmp:  # workers rebuild the policy from a bundle of the same weights
        bundle.export(trainer.algo.actor, trainer.spec, f"{tmp}/b", algorithm="moma-td3", steps=0, seed=0)
        t = time.perf_counter()
        evaluate(None, "HalfCheetah-2x3", workers=args.workers, **kw,
                 policy_factory=functools.partial(bundle_team_policy, f"{tmp}/b"))
        tp = time.perf_counter() - t
    print(f"eval_parallel_speedup={ts / tp:.2f} (batched over {args.workers} worker processes {n / tp:.2f} episodes/s, "
          f"one at a time {n / ts:.2f} episodes/s, start-up of the workers included)", flush=True)


if __name__ == "__main__":  # guarded: the parallel evaluation spawns worker processes
    main()
