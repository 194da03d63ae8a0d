"""moma-trainer-node stops on SIGTERM as on SIGINT (issue 38): it finishes the episode, writes the checkpoint and
exits 143 / 130 with no traceback (before: rclpy's handler shut its context down at once, `RCLError: publisher's
context is invalid`, and training went on); `-p resume:=true` continues from that checkpoint to the end.

It evaluates and checkpoints only at its end here, so a checkpoint found after the signal is the signal's."""
import json
import os
import signal

import pytest

from ros_graph import PY
from moma_bringup.stack import ros_args

STEPS = 800
PARAMS = dict(task="Hopper-3x1", steps=STEPS, eval_every_episodes=100_000, eval_weights=3, eval_episodes=1,
              max_episode_steps=50, learning_starts=100, announce_linger_s=0.0)


def trainer_cmd(out, **more):
    return [PY, "-m", "moma_trainer.trainer_node", *ros_args({**PARAMS, "out": str(out), **more})]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_trainer_node_signalled_mid_run_writes_its_checkpoint_exits_128_plus_the_signal_and_resumes(ros, tmp_path, sig):
    procs, lis = ros
    out = tmp_path / "run"
    trainer = procs.start("trainer", trainer_cmd(out))
    lis.wait_for(lambda: int(lis.diag.get("trainer", {}).get("step", 0)) > 0, 120, "the trainer's first steps")
    assert not (out / "checkpoint").exists()
    os.kill(trainer.pid, sig)
    assert trainer.wait(timeout=120) == 128 + sig, procs.log("trainer")
    log = procs.log("trainer")
    name = signal.Signals(sig).name
    assert "Traceback" not in log and "RCLError" not in log, log
    assert f"{name}: finishing this episode, then writing the checkpoint" in log
    said = [l for l in log.splitlines() if l.startswith(f"[INFO] interrupted by {name} at step ")]
    assert len(said) == 1, log
    step = int(said[0].split(" at step ")[1].split()[0])
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert 0 < step == state["step"] < STEPS
    resumed = procs.start("resumed", trainer_cmd(out, resume=True))
    assert resumed.wait(timeout=300) == 0, procs.log("resumed")
    assert json.loads((out / "checkpoint" / "state.json").read_text())["step"] == STEPS
    assert (out / "bundles" / f"step_{STEPS:08d}" / "manifest.json").is_file()
