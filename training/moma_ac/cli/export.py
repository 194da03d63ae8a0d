"""moma-export: turn a training run's checkpoint into a policy bundle."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from moma_ac.deploy import bundle
from moma_ac.core import checkpoint, testbed
from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json
from moma_ac.core.algos import config_from_record, make_algo
from moma_ac.core.metrics import NAMES, summary_line


def load_run(run_dir: Path):
    """(algo with trained networks, spec, config, state) of a run directory."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.is_file():
        raise MomaError(f"{str(run_dir)!r} is not a run directory (no config.json)")
    cfg = json.loads(cfg_path.read_text())
    spec = testbed.task_spec(cfg["run"]["task"])
    algo_name = cfg["run"]["algo"]
    algo = make_algo(algo_name, spec, config_from_record(algo_name, cfg["algo_config"]))
    state = checkpoint.load_weights(run_dir / "checkpoint", algo)
    return algo, spec, cfg, state


def load_run_actor(run_dir: Path):
    """(actor, spec, config, state) of a run directory."""
    algo, spec, cfg, state = load_run(run_dir)
    return algo.actor, spec, cfg, state


def write_bundle_evaluation(out: Path, task_id: str, objectives, metrics: dict, record: dict, title: str,
                            before=None, before_label: str = "before") -> None:
    """metrics.json (metrics + front + per-omega returns), front.png and per_omega.png of a bundle (`before`:
    another policy's per-omega returns drawn beside, plotting.plot_per_omega)."""
    import numpy as np

    from moma_ac.util.plotting import plot_front, plot_per_omega
    atomic_write_json(out / "metrics.json", {**metrics, "task_id": task_id, **record})
    plot_front(np.asarray(record["returns"]), np.asarray(record["front"]), objectives, out / "front.png", title=title)
    plot_per_omega(np.asarray(record["utility_weights"]), np.asarray(record["utility_returns"]), objectives,
                   out / "per_omega.png", title=title, before=before, before_label=before_label)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-export", description=__doc__)
    p.add_argument("run", help="run directory written by moma-train")
    p.add_argument("--out", required=True, help="bundle directory to write (replaced atomically)")
    p.add_argument("--evaluate", action="store_true",
                   help="evaluate the exported weights (100 + 50 omegas x 5 episodes, 1 thread) and record those metrics, "
                        "metrics.json, front.png and per_omega.png in the bundle (default: the run's last evaluation; its "
                        "metrics.json and front.png when it used that protocol at the exported step)")
    p.add_argument("--onnx", action="store_true",
                   help="also write agent_<i>.onnx per agent (inputs obs [B, obs_dim], omega [B, d]; output action "
                        "[B, act_dim]), listed in the manifest with their sha256")
    args = p.parse_args(argv)
    actor, spec, cfg, state = load_run_actor(Path(args.run))
    last = state["rows"][-1] if state.get("rows") else {}
    metrics = {k: last[k] for k in NAMES if k in last}
    if last:
        metrics.update(step=last["step"], eval_weights=cfg["run"]["eval_weights"],
                       eval_utility_weights=cfg["run"].get("utility_weights", 50), eval_episodes=cfg["run"]["eval_episodes"])
    from moma_ac.util.io import ensure_writable_dir
    ensure_writable_dir(Path(args.out).resolve().parent)
    front = last.get("front", [])
    run = cfg["run"]
    full_protocol = ((run["eval_weights"], run.get("utility_weights", 50), run["eval_episodes"], run["max_episode_steps"])
                     == (100, 50, 5, 1000) and "utility_returns" in last)
    # the run's own evaluation stands for the bundle's when it is moma-eval's protocol at the exported step
    record = {k: last[k] for k in ("front", "returns", "utility_weights", "utility_returns")} \
        if full_protocol and last.get("step") == state["step"] else None
    if record is not None:
        metrics["eval_threads"] = run["threads"]  # moma-eval --threads N reproduces it bit for bit
    if args.evaluate:
        import torch

        from moma_ac.core.evaluation import EVAL_SEED, evaluate, evaluation_record
        from moma_ac.core.training import actor_policy
        torch.set_num_threads(1)  # what `moma-eval --threads 1` reproduces bit for bit
        cs = evaluate(actor_policy(actor), spec.task_id, 100, 5, seed=EVAL_SEED)
        metrics = {**cs.metrics(), "step": state["step"], "eval_weights": 100, "eval_utility_weights": 50,
                   "eval_episodes": 5, "eval_threads": 1}
        record = evaluation_record(cs)
        front = record["front"]
    out = bundle.export(actor, spec, args.out, algorithm=cfg["run"]["algo"], steps=state["step"],
                        seed=cfg["run"]["seed"], config=cfg["algo_config"], metrics=metrics, front=front)
    from moma_ac.studies.card import training_card
    from moma_ac.util.io import atomic_write_text
    atomic_write_text(out / "TRAINING.md", training_card(cfg, state.get("rows", []), metrics, args.out, args.run,
                                                          plots=record is not None))
    if record is not None:
        write_bundle_evaluation(out, spec.task_id, spec.objectives, metrics, record,
                                title=f"{spec.task_id} {cfg['run']['algo']} bundle, step {state['step']}")
        print(f"{'evaluated' if args.evaluate else 'recorded the run evaluation at this step'}: {summary_line(metrics)}")
    if args.onnx:
        from moma_ac.core.onnx_export import export_bundle
        files = export_bundle(out)
        print(f"ONNX: {', '.join(e['file'] for e in files)} (opset {files[0]['opset']})")
    print(f"bundle written: {out} ({spec.n_agents} agents, task {spec.task_id}, step {state['step']})")
    return 0


def cli() -> None:
    from moma_ac.cli.common import run_cli
    run_cli("moma-export", main)


if __name__ == "__main__":
    cli()
