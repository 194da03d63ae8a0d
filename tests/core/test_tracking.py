"""TensorBoard and W&B logging (moma_ac.core.tracking): what the event files and the offline W&B run hold, read back
with each tool's own reader, equals the run's metrics.csv."""
import csv
import json
import subprocess

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from conftest import BIN, run_cli
from moma_ac.core import metrics, tracking
from moma_ac.studies.outer_loop import train_outer_loop
from moma_ac.core.training import RunConfig, Trainer

SMALL = ["--task", "HalfCheetah-2x3", "--eval-every-episodes", "1", "--coverage-omegas", "3", "--eum-omegas", "3",
         "--eval-episodes", "1", "--max-episode-steps", "200", "--learning-starts", "200", "--batch-size", "32",
         "--hidden", "32", "--no-progress"]


def events(log_dir):
    ea = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "images": 0})
    ea.Reload()
    return ea


def csv_rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def assert_eval_scalars_equal_csv(ea, rows):
    for name in metrics.NAMES:  # TensorBoard stores float32: equal to the CSV's value rounded to float32
        got = [(e.step, e.value) for e in ea.Scalars(f"eval/{name}")]
        # nan equal to nan: consistency is nan where eu_cs <= 0 (a short run's early evaluations)
        np.testing.assert_array_equal(got, [(int(r["step"]), float(np.float32(float(r[name])))) for r in rows], name)


def test_tensorboard_event_files_equal_metrics_csv(tmp_path):
    out, tb = tmp_path / "run", tmp_path / "tb"
    res = run_cli("moma-train", *SMALL, "--steps", "2400", "--out", out, "--tensorboard", tb)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = csv_rows(out)
    assert len(rows) == 12  # one evaluation per 200-step episode
    ea = events(tb)
    assert_eval_scalars_equal_csv(ea, rows)
    assert [e.step for e in ea.Images("eval/front")] == [int(r["step"]) for r in rows]  # the front per evaluation
    tags = set(ea.Tags()["scalars"])
    # 2200 updates after learning_starts, averaged 1000 at a time: 2 points of each training scalar
    for tag in ("train/critic_loss", "train/actor_loss", "train/q_mean/forward_velocity", "train/q_mean/control_cost"):
        assert tag in tags and len(ea.Scalars(tag)) == 2 and all(np.isfinite(e.value) for e in ea.Scalars(tag))
    speed = ea.Scalars("train/env_steps_per_s")
    assert [e.step for e in speed] == list(range(200, 2401, 200)) and all(e.value > 0 for e in speed)
    assert json.loads((out / "config.json").read_text())["run"]["tensorboard"] == str(tb)


def test_tensorboard_of_a_resumed_run_drops_what_came_after_the_checkpoint(tmp_path):
    """A run killed after its last checkpoint logged evaluations metrics.csv no longer holds on resume:
    the resumed writer's purge_step removes them, so TensorBoard shows each step once, as metrics.csv does."""
    common = dict(task="HalfCheetah-2x3", seed=0, out=str(tmp_path / "run"), tensorboard=str(tmp_path / "tb"),
                  eval_every_episodes=1, eval_weights=3, utility_weights=3, eval_episodes=1, max_episode_steps=100,
                  checkpoint_every=10 ** 6)
    from moma_ac.core.algos import make_config
    cfg = make_config("moma-td3", learning_starts=100, batch_size=16, hidden=(16,))
    first = Trainer(RunConfig(steps=300, **common), cfg, progress=False)
    first.train()  # evaluations (and checkpoints) at 100, 200, 300
    # as if killed after evaluating at 400 but before that checkpoint's files were complete: the next run resumes at 300
    first.tracker = tracking.tracker_for(first.run, first.spec.objectives, first.describe())
    first.tracker.evaluation({**first.state["rows"][-1], "step": 400, "eum": 123.0})
    first.tracker.close()
    resumed = Trainer(RunConfig(steps=500, **common), cfg, resume=True, progress=False)
    resumed.train()
    rows = csv_rows(tmp_path / "run")
    assert [int(r["step"]) for r in rows] == [100, 200, 300, 400, 500]
    assert_eval_scalars_equal_csv(events(tmp_path / "tb"), rows)


def test_outer_loop_logs_its_coverage_set_and_each_member(tmp_path):
    run = RunConfig(task="HalfCheetah-2x3", algo="outer-td3", steps=300, seed=0, out=str(tmp_path / "run"),
                    tensorboard=str(tmp_path / "tb"), eval_weights=3, utility_weights=3, eval_episodes=1,
                    max_episode_steps=100)
    from moma_ac.core.algos import make_config
    train_outer_loop(run, make_config("moma-td3", learning_starts=50, batch_size=16, hidden=(16,)), grid_size=3,
                     progress=False)
    assert_eval_scalars_equal_csv(events(tmp_path / "tb"), csv_rows(tmp_path / "run"))
    for k in range(3):  # a scalar MA-TD3 per grid omega: its Q is of the utility omega . r
        assert "train/env_steps_per_s" in events(tmp_path / "tb" / f"omega_{k}").Tags()["scalars"]


def test_wandb_offline_run_holds_the_evaluations(tmp_path):
    """--wandb needs no network (offline by default); `wandb leet inspect --json` reads the run back."""
    out = tmp_path / "run"
    res = run_cli("moma-train", *SMALL, "--steps", "600", "--out", out, "--wandb",
                  env={"PATH": str(BIN), "HOME": str(tmp_path)})  # a plain environment: no WANDB_* settings
    assert res.returncode == 0, res.stderr[-2000:]
    logs = list((out / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(logs) == 1
    dump = subprocess.run([str(BIN / "wandb"), "leet", "inspect", "--json", str(logs[0])], capture_output=True,
                          text=True, timeout=120, env={"PATH": str(BIN), "HOME": str(tmp_path)})
    assert dump.returncode == 0, dump.stderr
    history = [json.loads(line)["history"]["item"] for line in dump.stdout.splitlines()
               if json.loads(line).get("type") == "history"]
    evals = [h for h in history if "eval/eum" in h]
    rows = csv_rows(out)
    # float(): W&B's history holds a nan as "NaN" (consistency where eu_cs <= 0)
    assert [(h["env_step"], *(float(h[f"eval/{k}"]) for k in metrics.NAMES)) for h in evals] == \
        [(int(r["step"]), *(pytest.approx(float(r[k]), rel=1e-12, nan_ok=True) for k in metrics.NAMES)) for r in rows]
    assert sum("eval/front.path" in h for h in history) == len(rows)
