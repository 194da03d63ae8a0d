"""moma-export: turn a training run's checkpoint into a policy bundle."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import bundle, checkpoint, testbed
from ..errors import MomaError
from ..algos import make_algo, make_config


def load_run_actor(run_dir: Path):
    """(actor, spec, config, state) of a run directory."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise MomaError(f"{str(run_dir)!r} is not a run directory (no config.json)")
    cfg = json.loads(cfg_path.read_text())
    spec = testbed.task_spec(cfg["run"]["task"])
    algo_name = cfg["run"]["algo"]
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg["algo_config"].items()}
    algo = make_algo(algo_name, spec, make_config(algo_name, **overrides))
    state = checkpoint.load_weights(run_dir / "checkpoint", algo)
    return algo.actor, spec, cfg, state


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-export", description=__doc__)
    p.add_argument("run", help="run directory written by moma-train")
    p.add_argument("--out", required=True, help="bundle directory to write (replaced atomically)")
    args = p.parse_args(argv)
    actor, spec, cfg, state = load_run_actor(Path(args.run))
    last = state["rows"][-1] if state.get("rows") else {}
    metrics = {k: last[k] for k in ("eum", "hv", "cardinality", "sparsity") if k in last}
    if last:
        metrics.update(step=last["step"], eval_weights=cfg["run"]["eval_weights"],
                       eval_episodes=cfg["run"]["eval_episodes"])
    from ..io import ensure_writable_dir
    ensure_writable_dir(Path(args.out).resolve().parent)
    out = bundle.export(actor, spec, args.out, algorithm=cfg["run"]["algo"], steps=state["step"],
                        seed=cfg["run"]["seed"], config=cfg["algo_config"], metrics=metrics,
                        front=last.get("front", []))
    print(f"bundle written: {out} ({spec.n_agents} agents, task {spec.task_id}, step {state['step']})")
    return 0


def cli() -> None:
    from .common import run_cli
    run_cli("moma-export", main)


if __name__ == "__main__":
    cli()
