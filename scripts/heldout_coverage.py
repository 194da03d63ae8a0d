"""A bundle's coverage set re-measured from start states it was not chosen on: how much of EU_cs (and so of the
consistency gap) is the max over noisy front points rather than what the policy gives up.

EU_cs takes, for each EUM omega, the best of 100 front points, each a 5-episode mean. Where episodes vary (a
Walker2d gait falls from some starts and not others), that max is biased upwards (the winner's curse) and
consistency = eum / eu_cs < 1 even for a policy that is as good as its front at every omega. This script keeps
the recorded choice (each EUM omega's best point in the bundle's metrics.json, moma-eval's starts) and measures
the same omegas' policies again from held-out starts (--seed, default 50000), with the EUM omegas' own policies:

    python scripts/heldout_coverage.py bundles/Walker2d-2x3 [--seed 50000] [--episodes 5] [--threads 1]

It prints eum and eu_cs on the held-out starts, eu_cs of the recorded choice on them (its honest value), and
both consistencies.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np

HELDOUT_SEED = 50_000  # core.evaluation.HELDOUT_SEED: not the report protocol's (10,000), the selection one's (20,000) or rollouts' (30,000)


def chosen_value(utility_weights: np.ndarray, chosen_on: np.ndarray, measured: np.ndarray) -> float:
    """Mean over the omegas u of u . measured[k*], k* = argmax_k u . chosen_on[k]: the coverage set's utility
    when the front point is picked on one set of episodes and scored on another."""
    best = np.argmax(utility_weights @ np.asarray(chosen_on, dtype=np.float64).T, axis=1)
    return float(np.einsum("ud,ud->u", utility_weights, np.asarray(measured, dtype=np.float64)[best]).mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bundle")
    p.add_argument("--seed", type=int, default=HELDOUT_SEED, help="episode e starts from reset(seed + e)")
    p.add_argument("--episodes", type=int, default=5, help="episodes per omega")
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    import torch

    from moma_ac.deploy import bundle
    from moma_ac.core import metrics
    from moma_ac.util.errors import MomaError
    from moma_ac.core.evaluation import EVAL_SEED, evaluate

    torch.set_num_threads(a.threads)
    try:
        if a.episodes < 1 or a.max_steps < 1:
            raise MomaError("--episodes and --max-steps must be >= 1")
        if a.seed == EVAL_SEED:
            raise MomaError(f"--seed {a.seed} is moma-eval's own: the starts would not be held out")
        recorded_path = Path(a.bundle) / "metrics.json"
        if not recorded_path.is_file():
            raise MomaError(f"{recorded_path} is missing: the recorded front comes from moma-eval --record")
        recorded = json.loads(recorded_path.read_text())
        team = bundle.load_team(a.bundle)
    except (MomaError, json.JSONDecodeError) as e:
        print(f"heldout_coverage: error: {e}", file=sys.stderr)
        sys.exit(2)
    returns, uw = np.array(recorded["returns"]), np.array(recorded["utility_weights"])
    task = team[0].manifest["task_id"]
    from moma_ac.core.evaluation import torch_team_policy  # moma-eval's forward: figures comparable to the record
    cs = evaluate(torch_team_policy(team), task, recorded["eval_weights"], a.episodes, seed=a.seed,
                  max_episode_steps=a.max_steps, n_utility_weights=len(uw))
    # evaluate() takes the same equally spaced omegas moma-eval recorded: the rows line up
    assert cs.returns.shape == returns.shape and np.allclose(cs.utility_weights, uw), "omegas differ from the record"
    held_out = cs.metrics()  # moma-eval's own figures, on the held-out starts
    eum, eu_cs = held_out["eum"], held_out["eu_cs"]
    honest = chosen_value(uw, returns, cs.returns)
    print(f"{task} {a.bundle}: {len(returns)} + {len(uw)} omegas x {a.episodes} episodes from reset({a.seed} + e)")
    print(f"  recorded (moma-eval's starts): eum {recorded['eum']:.2f}  eu_cs {recorded['eu_cs']:.2f}  "
          f"consistency {recorded['consistency']:.3f}")
    print(f"  held-out starts: eum {eum:.2f}  eu_cs {eu_cs:.2f}  consistency {metrics.consistency(eum, eu_cs):.3f}")
    print(f"  the recorded choice of front points, held-out starts: eu_cs {honest:.2f}  "
          f"consistency {metrics.consistency(eum, honest):.3f}")


if __name__ == "__main__":
    main()
