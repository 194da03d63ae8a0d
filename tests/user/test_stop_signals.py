"""SIGTERM is SIGINT, as service managers expect (issue 38): moma-train and moma-sweep, signalled mid-run, finish
the episode, write the checkpoint, exit 143 (SIGTERM) / 130 (SIGINT) with no traceback, and the resume continues
from that checkpoint (moma-train's ends like the run never interrupted).

The runs evaluate and checkpoint only at their end, so a checkpoint found after the signal is the signal's."""
import json
import os
import signal
import subprocess
import time

import pytest

from conftest import BIN, run_cli
from processes import kill_session

TRAIN = ["--task", "Hopper-3x1", "--steps", "1500", "--max-episode-steps", "50", "--eval-every-episodes", "100000",
         "--checkpoint-every", "100000", "--coverage-omegas", "3", "--eum-omegas", "3", "--eval-episodes", "1",
         "--learning-starts", "100", "--batch-size", "32", "--hidden", "32", "32", "--seed", "4", "--threads", "1",
         "--no-progress"]


def wait_for(predicate, timeout, what, proc=None):
    """Until predicate() (a file the run writes: polled, no event exists for it), or fail after `timeout`."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc is None or proc.poll() is None, f"exited ({proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"timed out after {timeout}s waiting for {what}"
        time.sleep(0.05)


def step_of(path):
    try:
        return json.loads(path.read_text())["step"]
    except (OSError, ValueError, KeyError):
        return 0


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "run"
    proc = run_cli("moma-train", *TRAIN, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_moma_train_signalled_mid_run_writes_its_checkpoint_exits_128_plus_the_signal_and_resumes(
        tmp_path, uninterrupted, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen([str(BIN / "moma-train"), *TRAIN, "--out", str(out)], stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        wait_for(lambda: step_of(out / "progress.json") > 0, 120, "the first episode", proc)
        assert not (out / "checkpoint").exists()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    lines = [l for l in err.splitlines() if l.strip()]
    assert proc.returncode == 128 + sig and "Traceback" not in err, err
    name = signal.Signals(sig).name
    assert lines[0] == f"{name}: finishing this episode, then writing the checkpoint (send it again to stop at once)"
    assert len(lines) == 2 and lines[1].startswith(f"moma-train: interrupted by {name} at step "), lines
    step = int(lines[1].split(" at step ")[1].split()[0])
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert 0 < step == state["step"] < 1500 and state["sha256"]["step"] == step
    done = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(json.loads((out / "metrics.json").read_text())) == strip(uninterrupted)


SWEEP = ["--tasks", "Hopper-3x1", "--algos", "moma-td3", "--seeds", "2", "--steps", "1500", "--cpus", "2",
         *TRAIN[TRAIN.index("--max-episode-steps"):TRAIN.index("--seed")], "--no-progress"]


def test_moma_sweep_signalled_mid_run_has_each_run_write_its_checkpoint_and_exits_143(tmp_path):
    out = tmp_path / "sweep"
    runs = [out / "Hopper-3x1" / "moma-td3" / f"seed_{k}" for k in range(2)]
    proc = subprocess.Popen([str(BIN / "moma-sweep"), *SWEEP, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: all(step_of(r / "progress.json") > 0 for r in runs), 240, "both runs' first episodes", proc)
        assert not any((r / "checkpoint").exists() for r in runs)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=240)
    finally:
        kill_session(proc.pid)  # the driver, Ray's head and its workers: none outlives the test
    assert proc.returncode == 143 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("moma-sweep: interrupted by SIGTERM"), err
    for r in runs:  # each run wrote its checkpoint at the signal, mid-run
        state = json.loads((r / "checkpoint" / "state.json").read_text())
        assert 0 < state["step"] < 1500 and not (r / "done.json").exists()
    done = run_cli("moma-sweep", *SWEEP, "--out", out, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert all((r / "done.json").exists() for r in runs)
