"""moma-overestimate RUN: utility-overestimation study of a trained run (critic estimate - realised)."""
from __future__ import annotations

import argparse
from pathlib import Path

from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json
from moma_ac.studies.overestimation import describe, study
from moma_ac.cli.common import run_cli
from moma_ac.core.runs import load_run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-overestimate", description=__doc__)
    p.add_argument("run", help="run directory written by moma-train (its checkpoint's critics and actor)")
    p.add_argument("--samples", type=int, default=100, help="(state, omega) samples, each one rollout (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled start states and omegas (default: %(default)s)")
    p.add_argument("--json", default=None, help="write the result (summary, errors, estimates, realised) here")
    a = p.parse_args(argv)
    algo, spec, cfg, _ = load_run(Path(a.run))
    if cfg["run"]["algo"] not in ("moma-td3", "moma-ddpg"):
        raise MomaError("the overestimation study needs a moma-td3 or moma-ddpg run (a centralised critic)")
    res = study(algo.actor, algo.critics, spec.task_id, a.samples, gamma=algo.cfg.gamma, seed=a.seed,
                max_episode_steps=cfg["run"]["max_episode_steps"], algo=cfg["run"]["algo"])
    print(f"{spec.task_id} {cfg['run']['algo']}: {describe(res)}")
    print(f"the paper's hypothesis for {res['algo']}: {res['paper_hypothesis']}; p = {res['p_paper']:.3g}")
    if a.json:
        atomic_write_json(a.json, res)
    return 0


def cli() -> None:
    run_cli("moma-overestimate", main)


if __name__ == "__main__":
    cli()
