"""What several test files share: the one-line-error check of the CLIs, a process holding a run's lock, and
killing a whole process session (a sweep's driver, Ray head and workers)."""
import os
import select
import signal
import subprocess
import sys
import time

import pytest


def assert_one_line_error(proc, text):
    assert proc.returncode != 0
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and text in lines[0], proc.stderr


HOLD = "import sys; from moma_ac.util.run_lock import RunLock; RunLock(sys.argv[1]).acquire(); print('held', flush=True); sys.stdin.read()"


class Holder:
    """Another process holding the claim on `run_dir` until stop() (or SIGKILL)."""

    def __init__(self, run_dir):
        run_dir.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 60)
        if not ready or self.proc.stdout.readline().strip() != "held":
            self.stop()
            pytest.fail("the holder process did not claim the run")

    def stop(self, sig=None):
        if self.proc.poll() is None:
            if sig is None:
                self.proc.stdin.close()  # it returns from stdin.read() and exits, releasing the claim
            else:
                self.proc.send_signal(sig)
        self.proc.wait(timeout=30)


def kill_session(sid: int) -> None:
    """SIGKILL every process of the sweep's session (driver, Ray head, workers) and wait until they are gone."""
    def members():
        out = subprocess.run(["ps", "-eo", "pid=,sid=,stat="], capture_output=True, text=True).stdout.split("\n")
        return [int(p) for p, s, st in (l.split() for l in out if l.strip()) if int(s) == sid and not st.startswith("Z")]
    deadline = time.monotonic() + 30
    while (pids := members()) and time.monotonic() < deadline:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.2)
    assert not members()
