"""moma-overestimate RUN: utility-overestimation study of a trained run (critic estimate - realised)."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import MomaError
from ..overestimation import study
from .common import run_cli
from .export import load_run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-overestimate", description=__doc__)
    p.add_argument("run")
    p.add_argument("--samples", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    algo, spec, cfg, _ = load_run(Path(a.run))
    if cfg["run"]["algo"] not in ("moma-td3", "moma-ddpg"):
        raise MomaError("the overestimation study needs a moma-td3 or moma-ddpg run (a centralised critic)")
    res = study(algo.actor, algo.critics, spec.task_id, a.samples, gamma=algo.cfg.gamma, seed=a.seed,
                max_episode_steps=cfg["run"]["max_episode_steps"])
    print(f"{spec.task_id} {cfg['run']['algo']}: utility error mean {res['mean']:.2f} std {res['std']:.2f} "
          f"one-sided p {res['p_value']:.3g} (n={res['n']})")
    return 0


def cli() -> None:
    run_cli("moma-overestimate", main)


if __name__ == "__main__":
    cli()
