"""tests/helpers/background.py, the runner of the suite's long jobs: order, two at a time, failures said, low priority,
and nothing left running when it stops."""
import sys
import time
from pathlib import Path

import pytest

from background import Jobs

PY = Path(sys.executable)


def python(code: str):
    return lambda out, py: [str(py), "-c", code.replace("OUT", repr(str(out)))]


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_jobs_run_in_order_two_at_a_time_at_low_priority_and_failures_say_why():
    order = "import os, time; open(os.path.join(OUT, 'stamp'), 'w').write(str(time.monotonic_ns()))"
    jobs = Jobs({"a": python(order + "; time.sleep(1)"), "b": python(order + "; time.sleep(1)"), "c": python(order),
                 "nice": python("import os; print('nice', os.nice(0))"),
                 "fails": python("import sys; print('the reason'); sys.exit(3)"),
                 "unbuildable": lambda out, py: 1 / 0}, PY)
    try:
        jobs.start(["a", "b", "c", "nice", "fails", "unbuildable"])
        stamps = {n: int((jobs.finished(n, 60) / "stamp").read_text()) for n in "abc"}
        # c waits for a free slot: it starts after a and b, which started together (each runs 1 s)
        assert stamps["c"] - max(stamps["a"], stamps["b"]) > 0.5e9 > abs(stamps["a"] - stamps["b"])
        assert "nice 19" in (jobs.finished("nice", 60) / "log.txt").read_text()
        with pytest.raises(AssertionError, match=r"(?s)exited 3.*the reason"):
            jobs.finished("fails", 60)
        with pytest.raises(AssertionError, match="could not start: ZeroDivisionError"):
            jobs.finished("unbuildable", 60)
        with pytest.raises(AssertionError, match="was not started"):
            jobs.finished("never asked for", 1)
    finally:
        jobs.stop()
    assert not jobs.root.exists()


def test_stop_kills_and_reaps_running_jobs_and_starts_no_more():
    jobs = Jobs({"sleeps": python("import time; print('started', flush=True); time.sleep(600)"),
                 "queued": python("pass")}, PY, slots=1)
    jobs.start(["sleeps", "queued"])
    job = jobs.jobs["sleeps"]
    wait_for(lambda: job.log.is_file() and "started" in job.log.read_text(), 60, "the job to start")
    jobs.stop()
    assert job.proc.returncode == -9  # killed, and reaped: its exit status was collected
    assert jobs.jobs["queued"].proc is None
    with pytest.raises(AssertionError, match="stopped before it started"):
        jobs.finished("queued", 1)
