"""What a perfect moma-distill student of a bundle would score: the teacher itself, played at each omega's target
omega (the map moma-distill teaches, same settings), evaluated with moma-eval's protocol. The gap between this and
the distilled bundle is imitation error; the gap between this and eu_cs is the map's (candidates chosen on other
start states, gaits that fall on some).

    python scripts/gpi_bound.py BUNDLE [MORE_BUNDLES ...] [--tolerance 0.02] [--tolerance-abs 0] [--candidate-episodes 5]
        [--protocol report|select|heldout]

--protocol: report (default) to compare with a distilled bundle's recorded figures; select where the bound decides
a choice (which teachers, which settings: issue 40, choices never on the report protocol).

With more bundles (moma-distill's several teachers), each row is played by the teacher its target belongs to.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys


def main(argv=None) -> int:
    import torch

    from moma_ac.deploy import bundle
    from moma_ac.cli.common import add_dataclass_flags
    from moma_ac.studies.distill import DistillConfig, actor_from_team, by_source, candidate_map
    from moma_ac.util.errors import MomaError
    from moma_ac.core.evaluation import PROTOCOLS, EnvPool, evaluate_protocol
    from moma_ac.core.metrics import summary_line
    from moma_ac.core.training import actor_policy

    p = argparse.ArgumentParser(prog="gpi_bound", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bundle", nargs="+")
    p.add_argument("--protocol", choices=tuple(PROTOCOLS), default="report", help="the evaluation protocol (select "
                   "where the figures decide a choice)")
    # moma-distill's own flags for the settings the target map depends on (its defaults, its help)
    map_settings = ("tolerance", "tolerance_abs", "candidates", "candidate_episodes", "max_episode_steps")
    add_dataclass_flags(p, DistillConfig, skip=[f.name for f in dataclasses.fields(DistillConfig)
                                                if f.name not in map_settings])
    args = p.parse_args(argv)
    try:
        cfg = DistillConfig(**{name: getattr(args, name) for name in map_settings})
        cfg.check()
        teams = [bundle.load_team(b) for b in args.bundle]
    except MomaError as e:
        print(f"gpi_bound: error: {e}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    task = teams[0][0].manifest["task_id"]
    teachers = [actor_from_team(team).eval() for team in teams]
    pool = EnvPool(task, cfg.max_episode_steps)
    targets = candidate_map(teachers, task, cfg, pool)
    plays = [actor_policy(t) for t in teachers]

    def remapped(obs, w):
        target_w, source, _ = targets(w)
        return by_source(plays, source, obs, target_w)

    for name, policy in (("teacher", plays[0]), ("teacher at the targets", remapped)):
        cs = evaluate_protocol(policy, task, args.protocol, pool=pool, max_episode_steps=cfg.max_episode_steps)
        print(f"{name:>22}: {summary_line(cs.metrics())}")
    _, source, kept = targets(cs.utility_weights)
    shares = ", ".join(f"{path}: {int((source == k).sum())}" for k, path in enumerate(args.bundle))
    print(f"the {len(source)} EUM omegas' targets by teacher: {shares} ({int(kept.sum())} keep their own behaviour)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
