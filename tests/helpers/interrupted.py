"""A training run killed mid-episode (as a session's end or a crash kills it), and the check that a resumed run
ended exactly like the run never interrupted: test_learning's checkpoints and test_capsule's capsules."""
import json
from pathlib import Path

import pytest
import torch


def kill_after_checkpoints(trainer, monkeypatch, n: int = 2) -> int:
    """Train until the episode after the n-th checkpoint, and die there; the last checkpoint's step."""
    real_episode, saves = trainer.run_episode, []
    trainer.save_checkpoint = lambda save=trainer.save_checkpoint: (save(), saves.append(trainer.state["step"]))

    def episode_then_die():
        if len(saves) >= n:
            raise KeyboardInterrupt
        return real_episode()
    monkeypatch.setattr(trainer, "run_episode", episode_then_die)
    with pytest.raises(KeyboardInterrupt):
        trainer.train()
    return saves[-1]


def assert_ended_alike(whole, resumed, metrics_json: Path) -> None:
    """Same final weights (actor, critics, targets, Adam moments) and the same evaluations (metrics.json)."""
    for name, module in whole.algo.modules().items():
        other = resumed.algo.modules()[name].state_dict()
        assert all(torch.equal(v, other[k]) for k, v in module.state_dict().items()), name
    for name, opt in whole.algo.optimizers().items():
        a, b = opt.state_dict()["state"], resumed.algo.optimizers()[name].state_dict()["state"]
        assert all(torch.equal(a[k][s], b[k][s]) for k in a for s in a[k]), name
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(json.loads(metrics_json.read_text())) == strip(whole.state["rows"])
