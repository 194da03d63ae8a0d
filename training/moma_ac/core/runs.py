"""A training run's directory as the other tools read it: its trained networks back (moma-export, moma-eval,
moma-overestimate, the scripts), and a bundle's evaluation files written next to its manifest."""
from __future__ import annotations

import json
from pathlib import Path

from moma_ac.util.errors import MomaError
from moma_ac.util.io import aside_dirs, atomic_write_json


RUN_MARKERS = ("config.json", "checkpoint", "metrics.csv")  # what makes a directory a training run's


def is_run_dir(path: Path) -> bool:
    """A training run's directory (moma-train --out): it holds config.json, checkpoint/ or metrics.csv."""
    return Path(path).is_dir() and any((Path(path) / m).exists() for m in RUN_MARKERS)


RUN_OWNED = ("checkpoint", "config.json", "metrics.csv", "metrics.json", "progress.json", "done.json", "wandb",
             "overestimation.json")  # the names a run's own machinery writes (besides hidden ones, metrics.*)


def run_owned_names(run: Path) -> set[str]:
    """RUN_OWNED, and the first name of its --tensorboard directory when that lies inside the run."""
    names = set(RUN_OWNED)
    try:
        tb = json.loads((run / "config.json").read_text())["run"].get("tensorboard") or ""
        if tb:
            tb_path = (run / tb).resolve() if not Path(tb).is_absolute() else Path(tb).resolve()
            for base in {run, run.resolve()}:
                if tb_path.is_relative_to(base) and tb_path != base:
                    names.add(tb_path.relative_to(base).parts[0])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return names


def export_target(run_dir: Path, out: Path, force: bool = False) -> Path:
    """Where `moma-export RUN --out OUT` may write its bundle (OUT resolved), or a MomaError naming why not; it
    checks before anything is written. OUT may be a new path (`RUN/bundle` too), an empty directory, or with
    `force` a previous bundle (its manifest says so). Never a file or a link, a directory of other files, a run
    directory, the run or a directory holding it, nor anything the run already holds."""
    from moma_ac.deploy import bundle

    run, given = Path(run_dir).resolve(), Path(out)
    if given.is_symlink():
        raise MomaError(f"--out {str(out)!r} is a symbolic link: name the directory itself")
    target = given.resolve()
    if target == run or run.is_relative_to(target):
        raise MomaError(f"--out {str(out)!r} {'is' if target == run else 'holds'} the run {str(run_dir)!r}: "
                        "exporting there would replace it; choose a new directory (e.g. RUN/bundle)")
    if is_run_dir(target):
        raise MomaError(f"--out {str(out)!r} is a training run's directory (it holds "
                        f"{', '.join(m for m in RUN_MARKERS if (target / m).exists())}); choose a new directory")
    if target.is_relative_to(run):
        first = target.relative_to(run).parts[0]
        if first in run_owned_names(run) or first.startswith((".", "metrics.")):
            raise MomaError(f"--out {str(out)!r} is something the run {str(run_dir)!r} holds or writes ({first}: its "
                            "checkpoint, records, lock or their copies); choose a new directory (e.g. RUN/bundle)")
        if target.exists() and not bundle.is_bundle(target):
            raise MomaError(f"--out {str(out)!r} is something the run {str(run_dir)!r} holds; choose a new directory")
        if held := [p.name for p in aside_dirs(target)]:
            raise MomaError(f"--out {str(out)!r}: the run {str(run_dir)!r} holds {', '.join(held)} beside it; "
                            "choose a new directory")
    if (problem := bundle.replaceable(target)) is not None:
        raise MomaError(f"--out {problem}: moma-export replaces only a previous bundle; choose a new directory")
    if target.is_dir() and any(target.iterdir()) and not force:
        raise MomaError(f"--out {str(out)!r} already holds a bundle: pass --force to replace it")
    return target


def load_run(run_dir: Path):
    """(algo with trained networks, spec, config, state) of a run directory."""
    from moma_ac.core import checkpoint, testbed  # torch: imported here, so that export_target answers at once
    from moma_ac.core.algos import config_from_record, make_algo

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

    from moma_ac.core.metrics import HV_REFERENCE
    from moma_ac.util.plotting import plot_front, plot_per_omega
    atomic_write_json(out / "metrics.json", {**metrics, "task_id": task_id, **record})
    plot_front(np.asarray(record["returns"]), np.asarray(record["front"]), objectives, out / "front.png", title=title,
               hv_ref=HV_REFERENCE)
    plot_per_omega(np.asarray(record["utility_weights"]), np.asarray(record["utility_returns"]), objectives,
                   out / "per_omega.png", title=title, before=before, before_label=before_label)
