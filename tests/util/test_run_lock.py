"""One writer per run directory (moma_ac.util.run_lock): a second process is refused with one clear message (a
trainer, a sweep's run), a killed holder leaves no stale claim, and a sweep leaves a run another process is
writing to it while its other runs finish."""
import errno
import json
import os
import signal
import subprocess
import sys

import pytest

from processes import HOLD, Holder
from conftest import run_cli
from moma_ac.util.run_lock import RunInUse, RunLock

@pytest.fixture
def holders():
    started = []
    yield lambda run_dir: started.append(Holder(run_dir)) or started[-1]
    for h in started:
        h.stop(signal.SIGKILL)


def test_a_second_process_is_refused_and_a_killed_holder_leaves_no_stale_claim(tmp_path, holders):
    run = tmp_path / "run"
    holder = holders(run)
    with pytest.raises(RunInUse, match=rf"'{run}' is in use by another process \(pid {holder.proc.pid} on .*, since "):
        RunLock(run).acquire()
    holder.stop(signal.SIGKILL)  # as a session's end kills a run: the kernel drops its flock
    with RunLock(run) as lock, RunLock(run) as again:  # re-entrant within this process (a sweep job, its Trainer)
        assert lock.held and again.held
        other = subprocess.run([sys.executable, "-c", HOLD, str(run)], input="", capture_output=True, text=True,
                               timeout=60)
        assert other.returncode == 1 and "RunInUse" in other.stderr and f"pid {os.getpid()}" in other.stderr
    assert not lock.held
    holders(run).stop()  # free again once this process let go of both claims


def test_a_filesystem_without_flock_runs_unlocked_and_says_so(tmp_path, monkeypatch):
    import fcntl

    def failing(code, why):
        def flock(fd, op):
            raise OSError(code, why)
        return flock
    monkeypatch.setattr(fcntl, "flock", failing(errno.ENOLCK, "No locks available"))  # some network mounts
    with pytest.warns(UserWarning, match=r"cannot lock \(No locks available\); nothing stops a second trainer"):
        lock = RunLock(tmp_path).acquire()
    assert lock.held
    lock.release()
    monkeypatch.setattr(fcntl, "flock", failing(errno.EIO, "I/O error"))
    with pytest.raises(OSError, match="I/O error"):  # any other failure is not hidden
        RunLock(tmp_path).acquire()


def test_moma_train_beside_a_run_in_use_exits_with_one_line_and_leaves_the_run_alone(tmp_path, holders):
    out = tmp_path / "run"
    tiny = ["--task", "Hopper-3x1", "--steps", "120", "--eval-every-episodes", "2", "--coverage-omegas", "2",
            "--eum-omegas", "2", "--eval-episodes", "1", "--max-episode-steps", "40", "--learning-starts", "50",
            "--batch-size", "16", "--hidden", "16", "--no-progress", "--out", out]
    assert run_cli("moma-train", *tiny).returncode == 0
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != ".run.lock"}
    holder = holders(out)
    beside = run_cli("moma-train", *tiny, "--resume")
    assert beside.returncode == 2 and beside.stderr.count("\n") == 1, beside.stderr
    assert beside.stderr.startswith(f"moma-train: error: run directory '{out}' is in use by another process "
                                    f"(pid {holder.proc.pid} on ")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != ".run.lock"} == written
    holder.stop()
    assert run_cli("moma-train", *tiny, "--resume").returncode == 0


def test_a_sweep_leaves_a_run_in_use_to_its_writer_and_finishes_the_others(tmp_path, holders):
    out = tmp_path / "sweep"
    sweep = ["--tasks", "Hopper-3x1", "--algos", "moma-td3", "--seeds", "2", "--steps", "120", "--eval-every-episodes",
             "2", "--coverage-omegas", "2", "--eum-omegas", "2", "--eval-episodes", "1", "--max-episode-steps", "40",
             "--learning-starts", "50", "--batch-size", "16", "--hidden", "16", "--cpus", "2", "--no-progress",
             "--out", out]
    seed_0, seed_1 = out / "Hopper-3x1" / "moma-td3" / "seed_0", out / "Hopper-3x1" / "moma-td3" / "seed_1"
    holder = holders(seed_1)
    res = run_cli("moma-sweep", *sweep, timeout=600)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "1 runs in" in res.stdout and "seed 0: eum=" in res.stdout
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith(f"moma-sweep: error: left to the other process, not run: run directory '{seed_1}' is in use "
                           f"by another process (pid {holder.proc.pid} on "), last
    assert (seed_0 / "done.json").is_file() and not (seed_1 / "config.json").exists()
    holder.stop()
    finished = (seed_0 / "done.json").stat().st_mtime_ns
    res = run_cli("moma-sweep", *sweep, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads((seed_1 / "done.json").read_text())["seed"] == 1
    assert (seed_0 / "done.json").stat().st_mtime_ns == finished  # skipped: it had finished
