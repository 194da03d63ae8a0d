"""The learning test's run (tests/core/test_learning.py), as a background job of the suite (tests/helpers/background.py): a
short MOMA-TD3 run and three negative controls, evaluated under one protocol; writes, per policy, its paper EUM
and the returns at the EUM omegas to the JSON file given:

    python tests/helpers/learning_job.py RESULT.json [--seed 0]
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np

SHORT = dict(task="HalfCheetah-2x3", eval_weights=11, eval_episodes=2, max_episode_steps=200)
# a small, fast learner for CI: batch 128 costs about half of the default 256's update time at 128-128; fewer
# updates than 35k (or gamma 0.95, tau 0.01, relabelling: 28k) failed at some seed (test_learning.py's comment)
LEARN = dict(learning_starts=5_000, hidden=(128, 128), batch_size=128, learning_rate=1e-3)
LEARN_STEPS = 40_000
EVAL = dict(n_weights=11, episodes_per_weight=2, max_episode_steps=200, n_utility_weights=11)


def zero_policy(obs, w):
    return np.zeros((obs.shape[0], 2, 3), dtype=np.float32)


def ignoring_omega(policy):
    """The trained actor with omega held at (0.5, 0.5), whatever omega it is asked about."""
    return lambda obs, w: policy(obs, np.full_like(w, 0.5))


def short_run_and_controls(run_dir: Path, seed: int = 0) -> dict:
    """A short MOMA-TD3 run (40k steps of 200-step episodes, 5k random, 128-128 networks, batch 128, lr 1e-3)
    and, under the same protocol (11 + 11 omegas x 2 episodes), the three negative controls. Each policy's
    CoverageSet."""
    from moma_ac.core.algos import make_config
    from moma_ac.core.evaluation import evaluate, random_policy
    from moma_ac.core.training import RunConfig, Trainer

    run = RunConfig(steps=LEARN_STEPS, seed=seed, out=str(run_dir), eval_every_episodes=10_000,
                    utility_weights=11, threads=1, **SHORT)  # 1 thread: the same numbers on every run of the test
    trainer = Trainer(run, make_config("moma-td3", **LEARN), progress=False)
    trainer.train()
    trained = trainer.policy()
    policies = {"trained": trained, "zero torque": zero_policy, "uniform random": random_policy(3, 2, seed=seed),
                "omega ignored": ignoring_omega(trained)}
    return {name: evaluate(p, "HalfCheetah-2x3", **EVAL) for name, p in policies.items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("result")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cs = short_run_and_controls(Path(tmp) / "run", a.seed)
    result = {name: {"eum": c.metrics()["eum"], "utility_weights": c.utility_weights.tolist(),
                     "utility_returns": c.utility_returns.tolist()} for name, c in cs.items()}
    tmp_file = f"{a.result}.tmp"
    Path(tmp_file).write_text(json.dumps(result))
    os.replace(tmp_file, a.result)  # whole or absent


if __name__ == "__main__":
    main()
