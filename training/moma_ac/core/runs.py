"""A training run's directory as the other tools read it: its trained networks back (moma-export, moma-eval,
moma-overestimate, the scripts), and a bundle's evaluation files written next to its manifest."""
from __future__ import annotations

import json
from pathlib import Path

from moma_ac.core import checkpoint, testbed
from moma_ac.core.algos import config_from_record, make_algo
from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json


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
